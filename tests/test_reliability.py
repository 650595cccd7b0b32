"""State that survives: tamper-evident checkpoints, typed metadata, unfinished trainings
refused, ordinary file modes, a locked manifest, a report even when every test errors."""

from __future__ import annotations

import json
import os
import stat
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from robustcheck.checkpoint import load_agent_file, load_tensors, save_agent
from robustcheck.errors import CheckpointError
from robustcheck.zoo import Zoo, read_manifest

pytest_plugins = ["pytester"]
ZOO = "FetchReach-v4/ddpg"


@pytest.fixture(scope="module")
def zoo_checkpoint():
    return Zoo.discover().resolve(ZOO)[0]


def _rewrite_meta(src: Path, dst: Path, change) -> None:
    """Edit a checkpoint's JSON metadata in place of its bytes, as a tamperer would."""
    data = src.read_bytes()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    meta = json.loads(header["__metadata__"]["robustcheck"])
    change(meta)
    header["__metadata__"]["robustcheck"] = json.dumps(meta)
    raw = json.dumps(header).encode()
    raw += b" " * (-len(raw) % 8)
    dst.write_bytes(struct.pack("<Q", len(raw)) + raw + data[8 + n :])


def _resaved(zoo_checkpoint, tmp_path, **meta_changes) -> Path:
    agent, meta = load_agent_file(zoo_checkpoint)
    keep = {k: v for k, v in meta.items() if k not in ("path", "sha256", "meta_verified")}
    out = tmp_path / "agent.safetensors"
    save_agent(out, agent, {**keep, **meta_changes})
    return out


def test_edited_metadata_fails_the_integrity_check(zoo_checkpoint, tmp_path):
    saved = _resaved(zoo_checkpoint, tmp_path)
    assert load_tensors(saved)[1]["meta_verified"] is True
    edited = tmp_path / "edited.safetensors"
    _rewrite_meta(saved, edited, lambda m: m["dataset"].update(path="/tmp/elsewhere"))
    with pytest.raises(CheckpointError, match="metadata was edited"):
        load_agent_file(edited)
    # files from before the metadata digest load, marked unverified
    assert load_tensors(zoo_checkpoint)[1]["meta_verified"] is False


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("env_id", 3),
        ("obs_dim", "10"),
        ("obs_dim", None),
        ("action_dim", -4),
        ("goal_dim", True),
        ("algo", ""),
    ],
)
def test_metadata_of_the_wrong_type_is_one_clear_error(zoo_checkpoint, tmp_path, field, value):
    bad = _resaved(zoo_checkpoint, tmp_path, **{field: value})
    with pytest.raises(CheckpointError, match=field):
        load_agent_file(bad)


def test_an_unfinished_training_is_refused(zoo_checkpoint, tmp_path):
    partial = _resaved(zoo_checkpoint, tmp_path, finished=False, epochs_done=3)
    with pytest.raises(CheckpointError, match=r"unfinished training.*--resume"):
        load_agent_file(partial)


def test_outputs_get_ordinary_file_modes(zoo_checkpoint, tmp_path):
    out = _resaved(zoo_checkpoint, tmp_path)
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask


_ADDER = """
import sys
from robustcheck.zoo import Zoo
zoo = Zoo(sys.argv[1])
for i in range(int(sys.argv[3])):
    zoo.write_entry(f"{sys.argv[2]}/{i}", {"file": "x.safetensors", "n": i})
"""


def test_two_processes_adding_to_one_manifest_lose_no_entry(tmp_path):
    procs = [
        subprocess.Popen([sys.executable, "-c", _ADDER, str(tmp_path), who, "60"])
        for who in ("A", "B")
    ]
    assert all(p.wait(timeout=120) == 0 for p in procs)
    entries = read_manifest(tmp_path)
    assert len(entries) == 120
    assert {n.split("/")[0] for n in entries} == {"A", "B"}


def test_a_report_is_written_even_when_every_test_errors(pytester):
    pytester.makepyfile("def test_x(robustness):\n    raise RuntimeError('setup broke')\n")
    report = pytester.path / "r.json"
    result = pytester.runpytest("--robustcheck-report", str(report))
    result.assert_outcomes(failed=1)
    doc = json.loads(report.read_text())
    assert doc["version"] == 1 and doc["evaluations"] == []
    assert [(f["test"], f["why"]) for f in doc["failed_tests"]] == [
        (
            "test_a_report_is_written_even_when_every_test_errors.py::test_x",
            "RuntimeError: setup broke",
        )
    ]
