"""Spec strings: ``scr-pgd(eps=0.1, target=state, neg=-s-g)`` ⇄ attack objects.

The same strings are used by the CLI, the pytest plugin, hypothesis strategies and the
reports; :func:`parse` is the inverse of ``str(attack)``.
"""

from __future__ import annotations

import ast
import inspect
import itertools
import re
import textwrap
from dataclasses import dataclass, fields
from typing import Any

from robustcheck.attacks.base import Attack
from robustcheck.attacks.kinds import KINDS
from robustcheck.errors import UsageError, did_you_mean

_SPEC = re.compile(r"^\s*([a-z][a-z0-9-]*)\s*(?:\((.*)\))?\s*$", re.IGNORECASE | re.DOTALL)
_ALIASES = {"clean": "none", "nature": "none", "worst-of": "worst"}

KEY_ALIASES: dict[str, str] = {
    "alpha": "step",  # torchattacks
    "eps_step": "step",  # Adversarial Robustness Toolbox (ART)
    "eps_iter": "step",  # CleverHans
    "max_iter": "steps",  # ART
    "nb_iter": "steps",  # CleverHans
}
"""Parameter names users know from torchattacks, ART and CleverHans, and the key each one
means here (specs print the canonical key: ``parse("scr-pgd(alpha=0.02)")`` is
``scr-pgd(eps=0.1, target=state, neg=-s-g, step=0.02)``)."""


def _value(key: str, raw: str, default: Any) -> Any:
    raw = raw.strip()
    if key in ("random_start",):
        low = raw.lower()
        if low in ("true", "1", "yes"):
            return True
        if low in ("false", "0", "no"):
            return False
        raise UsageError(f"{key} must be true or false, got {raw!r}")
    if key == "steps":
        try:
            return int(raw)
        except ValueError:
            raise UsageError(f"steps must be an integer, got {raw!r}") from None
    if key in ("eps", "eps_goal", "step"):
        try:
            return float(raw)
        except ValueError:
            raise UsageError(f"{key} must be a number, got {raw!r}") from None
    return raw.lower()  # the choices (target, space, neg, update) are lower-case names


def parse(spec: str | Attack) -> Attack:
    """Parse a spec string (an :class:`Attack` passes through).

    Example:
        >>> a = parse("scr-pgd(eps=0.1, target=state, neg=-s-g)")
        >>> str(a)
        'scr-pgd(eps=0.1, target=state, neg=-s-g)'
        >>> parse(str(a)) == a
        True
    """
    if isinstance(spec, Attack):
        return spec
    m = _SPEC.match(str(spec))
    if not m:
        raise UsageError(
            f"cannot parse attack spec {spec!r}: write it as kind(key=value, ...), "
            f"e.g. scr-pgd(eps=0.1, target=state, neg=-s-g)"
        )
    kind = _ALIASES.get(m.group(1).lower(), m.group(1).lower())
    cls = KINDS.get(kind)
    if cls is None:
        raise UsageError(
            f"unknown attack {m.group(1)!r}: choose one of {', '.join(KINDS)}."
            + did_you_mean(kind, [*KINDS, *_ALIASES])
        )
    allowed = {f.name: f.default for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    spelt: dict[str, str] = {}  # (how each key was written: an alias names it too)
    body = (m.group(2) or "").strip()
    if kind == "none" and body:  # the clean evaluation perturbs nothing: a key means a typo
        raise UsageError(
            f"attack spec {spec!r}: the clean evaluation takes no parameters: write none"
        )
    for part in filter(None, (p.strip() for p in body.split(","))):
        if "=" not in part:
            raise UsageError(f"attack spec {spec!r}: expected key=value, got {part!r}")
        key, raw = (x.strip() for x in part.split("=", 1))
        written = key.replace("-", "_").lower()
        key = KEY_ALIASES.get(written, written) if written not in allowed else written
        if key not in allowed:
            aliases = [a for a, k in KEY_ALIASES.items() if k in allowed]
            also = f" (or the aliases {', '.join(aliases)})" if aliases else ""
            raise UsageError(
                f"attack {kind!r} has no parameter {written!r}: it takes {', '.join(allowed)}{also}"
            )
        if key in kwargs:
            how = "" if spelt[key] == written else f" (as {spelt[key]} and {written})"
            raise UsageError(f"attack spec {spec!r} sets {key} twice{how}: give it once")
        spelt[key] = written
        if "=" in raw:  # `eps=0.1 neg=s-g`: two keys where a comma is missing
            raise UsageError(f"attack spec {spec!r}: {part!r} holds two keys: separate them by ','")
        if ")" in raw or "(" in raw:
            raise UsageError(f"attack spec {spec!r}: unbalanced parentheses near {part!r}")
        kwargs[key] = _value(key, raw, allowed[key])
    return cls(**kwargs)


def parse_many(specs: str | list[str]) -> list[Attack]:
    """Parse a list of specs, or one string of specs separated by ``;``."""
    if isinstance(specs, str):
        specs = [s for s in specs.split(";") if s.strip()]
    return [parse(s) for s in specs]


@dataclass(frozen=True)
class Key:
    """One key of an attack spec: its name, default and meaning."""

    name: str
    """The key as written in a spec (``eps``, ``neg``, …)."""
    default: Any
    """Its value when the spec leaves it out."""
    doc: str
    """What it means (the attack class's field docstring)."""
    aliases: tuple[str, ...] = ()
    """Other names a spec may give it (:data:`KEY_ALIASES`: ``alpha``, ``eps_step``, …)."""


@dataclass(frozen=True)
class Kind:
    """One attack kind of :data:`~robustcheck.attacks.KINDS`, described."""

    name: str
    """The kind as written in a spec (``scr-pgd``)."""
    doc: str
    """What the attack does (its class docstring's first paragraph)."""
    keys: tuple[Key, ...]
    """Every key it takes."""
    needs_critic: bool
    """Whether it needs the agent's critic Q(s, g, a)."""
    aliases: tuple[str, ...] = ()
    """Other names a spec may give the kind (``clean``, ``nature`` for ``none``)."""

    @property
    def example(self) -> str:
        """The spec of this kind with every default: ``parse(example)`` round-trips."""
        return str(KINDS[self.name]())


def _field_docs(cls: type) -> dict[str, str]:
    """The docstrings written under dataclass fields (``x: int = 0`` then ``\"\"\"…\"\"\"``),
    read from the class source along the MRO: one definition serves the code and the
    ``robustcheck attacks`` listing."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, after in itertools.pairwise(body):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def catalogue() -> list[Kind]:
    """Every attack kind with its keys, defaults and meaning (from :data:`KINDS`, the
    registry :func:`parse` and :mod:`robustcheck.strategies` use).

    Example:
        >>> [k.name for k in catalogue()][:3]
        ['none', 'uniform', 'sa-fgsm']
        >>> scr = next(k for k in catalogue() if k.name == "scr-pgd")
        >>> [key.name for key in scr.keys if key.name == "neg"], scr.needs_critic
        (['neg'], False)
    """
    out = []
    for name, cls in KINDS.items():
        docs = _field_docs(cls)
        # the clean evaluation perturbs nothing: its inherited keys mean nothing
        keys = tuple(
            Key(
                f.name,
                f.default,
                docs.get(f.name, ""),
                tuple(a for a, k in KEY_ALIASES.items() if k == f.name),
            )
            for f in fields(cls)
        )
        keys = () if name == "none" else keys
        doc = (inspect.getdoc(cls) or "").split("\n\n", 1)[0]
        aliases = tuple(a for a, k in _ALIASES.items() if k == name)
        out.append(Kind(name, " ".join(doc.split()), keys, bool(cls.needs_critic), aliases))
    return out
