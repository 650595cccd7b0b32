"""Checkpoints: safetensors + JSON metadata; every malformed file refused clearly."""

from __future__ import annotations

import pickle

import pytest
import torch

from robustcheck.agent import GCAgent
from robustcheck.checkpoint import load_agent_file, save_agent
from robustcheck.errors import CheckpointError


@pytest.fixture
def ckpt(tmp_path, reach_agent):
    path = tmp_path / "a.safetensors"
    save_agent(path, reach_agent, {"env_id": "FetchReach-v4", "algo": "ddpg"})
    return path


def test_round_trip(ckpt, reach_agent, reach_batch):
    agent, meta = load_agent_file(ckpt)
    s, g = reach_batch
    assert torch.equal(agent.act(s, g), reach_agent.act(s, g))
    assert meta["env_id"] == "FetchReach-v4" and meta["obs_dim"] == 10 and len(meta["sha256"]) == 64


def test_truncated_file_is_refused(ckpt):
    data = ckpt.read_bytes()
    ckpt.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_agent_file(ckpt)


def test_tampered_weights_are_refused(ckpt):
    data = bytearray(ckpt.read_bytes())
    data[-10] ^= 0xFF
    ckpt.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="integrity"):
        load_agent_file(ckpt)


def test_pickle_is_refused_without_unpickling(tmp_path):
    path = tmp_path / "evil.safetensors"

    class Boom:
        def __reduce__(self):
            return (exec, ("raise SystemExit('unpickled!')",))

    path.write_bytes(pickle.dumps(Boom()))
    with pytest.raises(CheckpointError, match="pickle"):
        load_agent_file(path)


def test_torch_save_zip_is_refused(tmp_path):
    path = tmp_path / "model.pt"
    torch.save({"w": torch.zeros(2)}, path)
    with pytest.raises(CheckpointError, match="zip"):
        load_agent_file(path)


def test_foreign_safetensors_without_metadata(tmp_path):
    from safetensors.torch import save_file

    path = tmp_path / "x.safetensors"
    save_file({"w": torch.zeros(2)}, str(path))
    with pytest.raises(CheckpointError, match="metadata"):
        load_agent_file(path)


def test_missing_file(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_agent_file(tmp_path / "nope.safetensors")


def test_metadata_that_does_not_fit_the_weights(tmp_path, reach_agent):
    path = tmp_path / "a.safetensors"
    agent = GCAgent(25, 3, 4)
    save_agent(path, agent, {"env_id": "FetchReach-v4", "algo": "ddpg", "obs_dim": 10})
    with pytest.raises(CheckpointError, match=r"do not fit .*size mismatch for s_norm.mean"):
        load_agent_file(path)  # (the message names the tensor)


def test_header_length_with_a_pickle_like_first_byte_still_loads(tmp_path, reach_agent):
    """Regression: a valid file whose header length starts with byte 0x80 is not a pickle."""
    for pad in range(0, 300, 7):
        path = tmp_path / f"a{pad}.safetensors"
        save_agent(path, reach_agent, {"env_id": "FetchReach-v4", "algo": "ddpg", "pad": "x" * pad})
        if path.read_bytes()[:1] == b"\x80":
            load_agent_file(path)
            return
    pytest.fail("no padding produced a 0x80 first byte")


# -- MLP agents share the format ---------------------------------------------------------------


@pytest.fixture
def mlp_ckpt(tmp_path):
    from torch import nn

    from robustcheck.agents import from_torch

    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(13, 16), nn.Tanh(), nn.Linear(16, 4), nn.Tanh())
    path = tmp_path / "m.safetensors"
    save_agent(path, from_torch(net, 10, 3), {"env_id": "FetchReach-v4", "algo": "torch"})
    return path


def test_mlp_round_trip_through_save_agent(mlp_ckpt, reach_batch):
    from robustcheck.agents import MLPAgent

    agent, meta = load_agent_file(mlp_ckpt)
    assert isinstance(agent, MLPAgent) and meta["architecture"]["kind"] == "mlp"
    assert agent.meta["sha256"] == meta["sha256"] and not meta["has_critic"]
    again, _ = load_agent_file(mlp_ckpt)
    s, g = reach_batch
    assert torch.equal(agent.act(s, g), again.act(s, g))


def test_tampered_mlp_weights_are_refused(mlp_ckpt):
    data = bytearray(mlp_ckpt.read_bytes())
    data[-10] ^= 0xFF
    mlp_ckpt.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="integrity"):
        load_agent_file(mlp_ckpt)


def test_an_unknown_architecture_kind_is_refused(mlp_ckpt):
    from robustcheck.checkpoint import load_tensors, save_tensors

    tensors, meta = load_tensors(mlp_ckpt)
    meta["architecture"]["kind"] = "transformer"
    save_tensors(mlp_ckpt, tensors, meta)
    with pytest.raises(CheckpointError, match=r"kind 'transformer'.*upgrade robustcheck"):
        load_agent_file(mlp_ckpt)


def test_an_sb3_zip_handed_in_as_a_checkpoint_says_how_to_convert(tmp_path):
    import zipfile

    path = tmp_path / "model.safetensors"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("policy.pth", b"")
    with pytest.raises(CheckpointError, match=r"robustcheck import MODEL\.zip --env"):
        load_agent_file(path)


def test_checkpoint_and_agents_import_in_either_order():
    """``checkpoint`` imports ``agents.mlp`` and ``agents`` imports ``checkpoint``: a fresh
    process importing ``checkpoint`` first (the other order is every other test's)."""
    import subprocess
    import sys

    code = (
        "import robustcheck.checkpoint as c, robustcheck.agents as a; assert a.save and c.MLPAgent"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
