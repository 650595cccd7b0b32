"""Read plain data out of a pickle without unpickling it.

robustcheck never unpickles a file a user hands in (a pickle can run any code when
loaded). Some files worth reading are pickles all the same, above all SB3's
``VecNormalize.save`` file, which holds the observation statistics a policy was trained
with. :func:`parse` walks the pickle's opcodes with :func:`pickletools.genops` and
replays them on a *symbolic* stack: strings, numbers, bytes, tuples, lists, dicts and
sets become ordinary Python values, while every reference to a class or function
(``GLOBAL``) becomes an inert :class:`Global` name and every call to one (``REDUCE``,
``NEWOBJ``) an inert :class:`Call` record of its arguments and state. Nothing named in the
file is imported or called, so a malicious pickle is just data here.

:func:`ndarray` then recognises numpy's own pickled forms of arrays and scalars (by the
names of the functions numpy pickles them with) and rebuilds them with
``numpy.frombuffer`` on the raw bytes, for numeric dtypes only.

Example:
    >>> import pickle
    >>> parse(pickle.dumps({"clip_obs": 10.0, "keys": ["a", "b"]}))
    {'clip_obs': 10.0, 'keys': ['a', 'b']}
"""

from __future__ import annotations

import io
import pickletools
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from robustcheck.errors import CheckpointError

MAX_BYTES = 64 << 20
"""The largest pickle :func:`parse` reads (a VecNormalize file is a few kB)."""
MAX_OPS = 2_000_000
"""The most opcodes :func:`parse` replays before it calls the file a pickle bomb."""


@dataclass(frozen=True)
class Global:
    """A class or function the pickle names (``module.name``), never imported."""

    module: str
    name: str

    @property
    def qualname(self) -> str:
        """``module.name``."""
        return f"{self.module}.{self.name}"


@dataclass(eq=False)
class Call:
    """A call the pickle asks for (``func(*args)``, then ``__setstate__(state)``), never made."""

    func: Any
    """What would be called: a :class:`Global` for any pickle numpy or SB3 writes."""
    args: tuple[Any, ...]
    """Its positional arguments."""
    kwargs: dict[Any, Any] = field(default_factory=dict)
    """Keyword arguments (``NEWOBJ_EX`` only)."""
    state: Any = None
    """What ``BUILD`` would hand to ``__setstate__`` (often the object's ``__dict__``)."""
    items: list[Any] = field(default_factory=list)
    """What ``APPEND``/``SETITEM`` would add to it (list or dict subclasses)."""

    @property
    def name(self) -> str:
        """The called global's ``module.name`` (``""`` if it is not a global)."""
        return self.func.qualname if isinstance(self.func, Global) else ""


class _Mark:
    """The stack marker ``MARK`` pushes."""


_MARK = _Mark()
_CONSTANTS = {"NONE": None, "NEWTRUE": True, "NEWFALSE": False}
_VALUE_OPS = {
    "INT", "BININT", "BININT1", "BININT2", "LONG", "LONG1", "LONG4", "FLOAT", "BINFLOAT",
    "STRING", "BINSTRING", "SHORT_BINSTRING", "UNICODE", "BINUNICODE", "SHORT_BINUNICODE",
    "BINUNICODE8", "BINBYTES", "SHORT_BINBYTES", "BINBYTES8",
}  # fmt: skip


def _fail(what: str, why: str) -> CheckpointError:
    return CheckpointError(f"{what} is not a readable pickle ({why}): re-save it")


def parse(data: bytes, what: str = "the file") -> Any:
    """The value a pickle describes, with classes and calls left symbolic (see the module
    docstring). ``what`` names the file in errors. Raises
    :class:`~robustcheck.errors.CheckpointError` for anything that is not a well-formed
    pickle of plain data, numpy arrays and objects' ``__dict__`` states: out-of-band
    buffers, persistent ids, extension codes, more than :data:`MAX_BYTES` bytes or
    :data:`MAX_OPS` opcodes."""
    if len(data) > MAX_BYTES:
        raise _fail(what, f"{len(data)} bytes, more than the {MAX_BYTES} a statistics file has")
    if data[:1] != b"\x80":
        raise _fail(what, "no pickle protocol header")
    stack: list[Any] = []
    memo: dict[int, Any] = {}
    try:
        for n, (op, arg, _) in enumerate(pickletools.genops(io.BytesIO(data))):
            if n >= MAX_OPS:
                raise _fail(what, f"more than {MAX_OPS} opcodes: a pickle bomb")
            name = op.name
            if name == "STOP":
                if len(stack) != 1:
                    raise _fail(what, "the stack does not end with one value")
                return stack[0]
            _step(name, arg, stack, memo)
    except CheckpointError:
        raise
    except (ValueError, IndexError, KeyError, TypeError, OverflowError, RecursionError) as e:
        raise _fail(what, f"{type(e).__name__}: {e}") from None
    raise _fail(what, "it ends without a STOP opcode (truncated?)")


def _pop_mark(stack: list[Any]) -> list[Any]:
    for i in range(len(stack) - 1, -1, -1):
        if stack[i] is _MARK:
            items = stack[i + 1 :]
            del stack[i:]
            return items
    raise ValueError("no MARK on the stack")


def _hashable(key: Any) -> Any:
    hash(key)  # a Call is hashable by identity; lists and dicts raise TypeError
    return key


def _step(name: str, arg: Any, stack: list[Any], memo: dict[int, Any]) -> None:
    """Replay one opcode on the symbolic stack."""
    if name in ("PROTO", "FRAME"):
        return
    if name in _CONSTANTS:
        stack.append(_CONSTANTS[name])
    elif name in _VALUE_OPS:
        stack.append(arg)
    elif name == "BYTEARRAY8":
        stack.append(bytes(arg))
    elif name == "MARK":
        stack.append(_MARK)
    elif name == "POP":
        stack.pop()
    elif name == "POP_MARK":
        _pop_mark(stack)
    elif name == "DUP":
        stack.append(stack[-1])
    elif name == "EMPTY_TUPLE":
        stack.append(())
    elif name == "TUPLE":
        stack.append(tuple(_pop_mark(stack)))
    elif name in ("TUPLE1", "TUPLE2", "TUPLE3"):
        k = int(name[-1])
        top = tuple(stack[-k:])
        if len(top) != k or any(i is _MARK for i in top):
            raise ValueError(f"{name} on a short stack")
        del stack[-k:]
        stack.append(top)
    elif name == "EMPTY_LIST":
        stack.append([])
    elif name == "LIST":
        stack.append(list(_pop_mark(stack)))
    elif name == "APPEND":
        value = stack.pop()
        _append(stack[-1], [value])
    elif name == "APPENDS":
        items = _pop_mark(stack)
        _append(stack[-1], items)
    elif name == "EMPTY_DICT":
        stack.append({})
    elif name == "DICT":
        items = _pop_mark(stack)
        stack.append({_hashable(items[i]): items[i + 1] for i in range(0, len(items) - 1, 2)})
    elif name == "SETITEM":
        value, key = stack.pop(), stack.pop()
        _setitems(stack[-1], [key, value])
    elif name == "SETITEMS":
        items = _pop_mark(stack)
        _setitems(stack[-1], items)
    elif name == "EMPTY_SET":
        stack.append(set())
    elif name == "ADDITEMS":
        items = _pop_mark(stack)
        target = stack[-1]
        if not isinstance(target, set):
            raise TypeError("ADDITEMS on a non-set")
        target.update(_hashable(i) for i in items)
    elif name == "FROZENSET":
        stack.append(frozenset(_hashable(i) for i in _pop_mark(stack)))
    elif name == "GLOBAL":
        module, _, attr = str(arg).partition(" ")
        stack.append(Global(module, attr))
    elif name == "STACK_GLOBAL":
        attr, module = stack.pop(), stack.pop()
        if not isinstance(module, str) or not isinstance(attr, str):
            raise TypeError("STACK_GLOBAL needs two strings")
        stack.append(Global(module, attr))
    elif name == "REDUCE":
        args, func = stack.pop(), stack.pop()
        if not isinstance(args, tuple):
            raise TypeError("REDUCE needs an argument tuple")
        stack.append(_plain(func, args))
    elif name == "NEWOBJ":
        args, cls = stack.pop(), stack.pop()
        if not isinstance(args, tuple):
            raise TypeError("NEWOBJ needs an argument tuple")
        stack.append(Call(cls, args))
    elif name == "NEWOBJ_EX":
        kwargs, args, cls = stack.pop(), stack.pop(), stack.pop()
        if not isinstance(args, tuple) or not isinstance(kwargs, dict):
            raise TypeError("NEWOBJ_EX needs a tuple and a dict")
        stack.append(Call(cls, args, dict(kwargs)))
    elif name == "INST":
        module, _, attr = str(arg).partition(" ")
        stack.append(Call(Global(module, attr), tuple(_pop_mark(stack))))
    elif name == "OBJ":
        items = _pop_mark(stack)
        if not items:
            raise ValueError("OBJ without a class")
        stack.append(Call(items[0], tuple(items[1:])))
    elif name == "BUILD":
        state = stack.pop()
        target = stack[-1]
        if not isinstance(target, Call):
            raise TypeError("BUILD on a plain value")
        target.state = state
    elif name in ("PUT", "BINPUT", "LONG_BINPUT"):
        memo[int(arg)] = stack[-1]
    elif name == "MEMOIZE":
        memo[len(memo)] = stack[-1]
    elif name in ("GET", "BINGET", "LONG_BINGET"):
        stack.append(memo[int(arg)])
    else:
        # PERSID, BINPERSID, EXT1/2/4, NEXT_BUFFER, READONLY_BUFFER: need the loader's help
        raise CheckpointError(f"a pickle opcode robustcheck does not read ({name})")


_BUILTINS = ("builtins", "__builtin__")


def _plain(func: Any, args: tuple[Any, ...]) -> Any:
    """How protocols 2 and 3 spell bytes and sets (``_codecs.encode(text, "latin1")``,
    ``builtins.set(list)``), read as the values they stand for; any other call stays a
    :class:`Call`. Nothing is called either way."""
    if isinstance(func, Global):
        if (func.module, func.name) == ("_codecs", "encode") and len(args) == 2:
            text, codec = args
            if isinstance(text, str) and codec in ("latin1", "latin-1"):
                return text.encode("latin1")
        if func.module in _BUILTINS and func.name in ("set", "frozenset") and len(args) <= 1:
            items = args[0] if args else []
            if isinstance(items, (list, tuple)):
                values = (_hashable(i) for i in items)
                return set(values) if func.name == "set" else frozenset(values)
        if func.module in _BUILTINS and func.name == "bytearray" and len(args) <= 2:
            if not args:
                return b""
            if isinstance(args[0], bytes) and len(args) == 1:
                return args[0]
    return Call(func, args)


def _append(target: Any, items: list[Any]) -> None:
    if isinstance(target, list):
        target.extend(items)
    elif isinstance(target, Call):
        target.items.extend(items)
    else:
        raise TypeError("APPEND on a non-list")


def _setitems(target: Any, items: list[Any]) -> None:
    if len(items) % 2:
        raise ValueError("SETITEMS with an odd number of items")
    pairs = [(items[i], items[i + 1]) for i in range(0, len(items), 2)]
    if isinstance(target, dict):
        for k, v in pairs:
            target[_hashable(k)] = v
    elif isinstance(target, Call):
        target.items.extend(pairs)
    else:
        raise TypeError("SETITEM on a non-dict")


# -- numpy ---------------------------------------------------------------------------------

_NUMPY_MODULES = ("numpy.core.multiarray", "numpy._core.multiarray")
_FROMBUFFER = ("numpy.core.numeric._frombuffer", "numpy._core.numeric._frombuffer")
_NUMERIC_KINDS = "biuf"


def _dtype(obj: Any) -> np.dtype[Any]:
    """The numeric dtype of numpy's pickled ``dtype(...)`` call."""
    if not (isinstance(obj, Call) and obj.name == "numpy.dtype" and obj.args):
        raise ValueError("not a pickled numpy dtype")
    code = obj.args[0]
    if not isinstance(code, str):
        raise ValueError("a dtype without a type code")
    order = "|"
    if isinstance(obj.state, tuple) and len(obj.state) > 1 and obj.state[1] in "<>|=":
        order = obj.state[1]
    dt = np.dtype(code)
    if dt.kind not in _NUMERIC_KINDS or dt.fields is not None or dt.subdtype is not None:
        raise ValueError(f"dtype {code!r} is not a plain number")
    return dt.newbyteorder(cast(Any, order)) if order in "<>" else dt


def _shape(obj: Any) -> tuple[int, ...]:
    if not isinstance(obj, tuple) or not all(isinstance(n, int) and n >= 0 for n in obj):
        raise ValueError("a malformed array shape")
    return obj


def ndarray(obj: Any) -> np.ndarray[Any, Any]:
    """A numeric numpy array (or scalar, as a 0-d array) from its pickled form in a
    :func:`parse` result, rebuilt from the raw bytes with ``numpy.frombuffer``; raises
    ``ValueError`` for anything else (object arrays included)."""
    if isinstance(obj, (int, float)) and not isinstance(obj, bool):
        return np.asarray(float(obj))
    if not isinstance(obj, Call):
        raise ValueError("not an array")
    if obj.name in (f"{m}._reconstruct" for m in _NUMPY_MODULES):
        # ndarray.__reduce__: _reconstruct(ndarray, (0,), b'b') then
        # __setstate__((version, shape, dtype, is_fortran, raw bytes))
        state = obj.state
        if not isinstance(state, tuple) or len(state) != 5:
            raise ValueError("an array without its data")
        _, shape, dt, fortran, raw = state
        dtype = _dtype(dt)
        if not isinstance(raw, bytes):
            raise ValueError("an array whose data is not raw bytes (an object array?)")
        shape = _shape(shape)
        arr = np.frombuffer(raw, dtype=dtype, count=int(np.prod(shape, dtype=np.int64)))
        return arr.reshape(shape, order="F" if fortran else "C").astype(dtype.newbyteorder("="))
    if obj.name in _FROMBUFFER and len(obj.args) == 4:
        # protocol 5: _frombuffer(buffer, dtype, shape, order)
        raw, dt, shape, order = obj.args
        dtype = _dtype(dt)
        if not isinstance(raw, bytes):
            raise ValueError("an array whose data is not in the pickle")
        shape = _shape(shape)
        arr = np.frombuffer(raw, dtype=dtype, count=int(np.prod(shape, dtype=np.int64)))
        return arr.reshape(shape, order="F" if order == "F" else "C").astype(
            dtype.newbyteorder("=")
        )
    if obj.name in (f"{m}.scalar" for m in _NUMPY_MODULES) and len(obj.args) == 2:
        dt, raw = obj.args
        dtype = _dtype(dt)
        if not isinstance(raw, bytes) or len(raw) != dtype.itemsize:
            raise ValueError("a numpy scalar without its bytes")
        return np.frombuffer(raw, dtype=dtype, count=1).reshape(()).astype(dtype.newbyteorder("="))
    raise ValueError(f"not a numpy array ({obj.name or 'a call'})")


def number(obj: Any) -> float:
    """A Python or numpy number from a :func:`parse` result, as a float (``ValueError``
    otherwise)."""
    if isinstance(obj, bool):
        raise ValueError("a boolean, not a number")
    arr = ndarray(obj)
    if arr.shape != ():
        raise ValueError("an array, not a number")
    return float(arr)
