"""Pickles read by walking their opcodes: plain data comes back, nothing is executed."""

from __future__ import annotations

import pickle
import time
from pathlib import Path

import numpy as np
import pytest

from robustcheck import safepickle
from robustcheck.errors import CheckpointError

PROTOCOLS = range(2, pickle.HIGHEST_PROTOCOL + 1)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_plain_data_comes_back(protocol):
    value = {
        "clip_obs": 10.0,
        "epsilon": 1e-8,
        "keys": ["achieved_goal", "desired_goal"],
        "flags": (True, False, None),
        "big": 2**70,
        "neg": -3,
        "raw": b"\x00\x01",
        "set": frozenset({1, 2}),
        "nested": {"a": [1, [2, [3]]]},
    }
    assert safepickle.parse(pickle.dumps(value, protocol=protocol)) == value


@pytest.mark.parametrize("protocol", PROTOCOLS)
@pytest.mark.parametrize("dtype", ["<f8", "<f4", ">f8", "<i4", "u1"])
def test_numpy_arrays_and_scalars_are_rebuilt_from_bytes(protocol, dtype):
    arr = (np.arange(12, dtype=np.float64).reshape(3, 4) * 1.5).astype(dtype)
    got = safepickle.ndarray(safepickle.parse(pickle.dumps(arr, protocol=protocol)))
    np.testing.assert_array_equal(got, arr)
    assert got.shape == (3, 4) and got.dtype == arr.dtype.newbyteorder("=")
    fortran = np.asfortranarray(arr)
    np.testing.assert_array_equal(
        safepickle.ndarray(safepickle.parse(pickle.dumps(fortran, protocol=protocol))), arr
    )
    scalar = np.float64(2.5)
    assert safepickle.number(safepickle.parse(pickle.dumps(scalar, protocol=protocol))) == 2.5


def test_object_arrays_are_refused():
    arr = np.array([{"a": 1}, None], dtype=object)
    with pytest.raises(ValueError):
        safepickle.ndarray(safepickle.parse(pickle.dumps(arr, protocol=4)))


def _mark(path: str) -> None:  # pragma: no cover - must never run
    Path(path).write_text("executed")


class _Payload:
    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (_mark, (self.marker,))


@pytest.mark.parametrize("protocol", [0, 1, *PROTOCOLS])
def test_a_malicious_pickle_is_only_data(tmp_path, protocol):
    marker = tmp_path / "marker"
    raw = pickle.dumps({"obs_rms": _Payload(marker)}, protocol=protocol)
    if protocol < 2:
        with pytest.raises(CheckpointError, match="no pickle protocol header"):
            safepickle.parse(raw)
        return
    out = safepickle.parse(raw)
    call = out["obs_rms"]
    assert isinstance(call, safepickle.Call) and call.name.endswith("._mark")
    assert call.args == (str(marker),)
    assert not marker.exists()
    call = safepickle.parse(pickle.dumps(_Os(), protocol=protocol))
    assert isinstance(call, safepickle.Call) and call.func.name == "system"  # named, not run


class _Os:
    def __reduce__(self):
        import os

        return (os.system, ("echo pwned",))


def test_a_billion_laughs_stays_small():
    """Shared references stay shared: 2**40 leaves cost 40 opcodes' worth."""
    a: list = []
    for _ in range(40):
        a = [a, a]
    raw = pickle.dumps(a, protocol=4)
    t0 = time.perf_counter()
    out = safepickle.parse(raw)
    assert time.perf_counter() - t0 < 1.0
    assert out[0] is out[1]


def test_a_pickle_bomb_by_opcode_count_is_refused(monkeypatch):
    monkeypatch.setattr(safepickle, "MAX_OPS", 1000)
    with pytest.raises(CheckpointError, match="pickle bomb"):
        safepickle.parse(pickle.dumps(list(range(5000)), protocol=4))


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        (pickle.dumps({"a": 1}, protocol=4)[:-3], "not a readable pickle"),
        (b"\x80\x04\x95\xff\xff\xff\xff", "not a readable pickle"),
        (b"\x80\x04Q.", "does not read \\(BINPERSID\\)"),
        (b"\x80\x04\x82\x01.", "does not read \\(EXT1\\)"),
        (b"not a pickle", "no pickle protocol header"),
        (b"\x80\x04N}.", "stack does not end with one value"),
    ],
)
def test_malformed_pickles_are_refused(raw, message):
    with pytest.raises(CheckpointError, match=message):
        safepickle.parse(raw)
