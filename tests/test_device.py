"""``--device`` for ``train`` and ``fix``: CPU is the default and gives the same bits given
explicitly; a bad device, or CUDA where there is none, is refused before any work; on CUDA
(skipped without it) one seed gives one set of weights, a resume continues the run bit
for bit, and the checkpoint loads on the CPU."""

from __future__ import annotations

import pytest
import torch

from robustcheck.algos import TrainConfig
from robustcheck.algos.callbacks import CleanEvaluation, TrainCallback, default_callbacks
from robustcheck.algos.checkpointer import Checkpointer
from robustcheck.algos.training import train
from robustcheck.checkpoint import load_agent_file, load_tensors
from robustcheck.cli import main
from robustcheck.data.dataset import save_dataset
from robustcheck.defenses.registry import get_algorithm
from robustcheck.errors import UsageError
from robustcheck.evaluation import check_device

ENV = "FetchReach-v4"
TINY = TrainConfig(
    epochs=2, cycles=2, batches=2, batch_size=32, eval_episodes=1, eval_critic_updates=4
)
# every kind of network and tensor an update makes on the device: targets (DDPG), GoFAR's
# value, discriminator and mixing weights, SimSR's target encoder and pairs, SAR's draws,
# SAReg's counter and balls, SCAA's twins, and the evaluation critic (GCSL, GoFAR)
ALGOS = ["ddpg", "gofar-simsr+sar", "gcsl+sareg+scaa"]
needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


class NoEval(TrainCallback):
    """Stands in for the clean evaluation (no rollouts): every epoch scores 0."""

    def on_epoch_end(self, run, row):
        row.eval_return, row.eval_success = 0.0, 0.0


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory, reach_episodes):
    path = tmp_path_factory.mktemp("data") / "reach-40"
    save_dataset(path, reach_episodes, ENV, recipe={"env_id": ENV})
    return str(path)


def _train(algo, data, cfg=TINY, evaluation=None, **kw):
    cbs = default_callbacks(ENV, cfg, evaluation=evaluation or NoEval())
    return train(get_algorithm(algo), data, ENV, cfg, callbacks=cbs, **kw)


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k].cpu(), b[k].cpu()), k


@pytest.mark.parametrize("algo", ALGOS)
def test_explicit_cpu_is_the_default_bit_for_bit(reach_data, algo):
    default = _train(algo, reach_data).agent
    explicit = _train(algo, reach_data, device="cpu").agent
    _same(default.state_dict(), explicit.state_dict())


def test_train_device_cpu_on_the_command_line_is_the_default(tmp_path, data_dir):
    """Through the CLI (clean evaluations included); a CPU checkpoint records no device."""
    argv = ["train", "--env", ENV, "--algo", "ddpg", "--dataset", data_dir, "--epochs", "1",
            "--cycles", "1", "--batches", "2", "--batch-size", "32", "--eval-episodes", "1",
            "--threads", "1", "--out"]  # fmt: skip
    assert main([*argv, str(tmp_path / "default.safetensors")]) == 0
    assert main([*argv, str(tmp_path / "cpu.safetensors"), "--device", "cpu"]) == 0
    (default, meta), (explicit, _) = (load_tensors(tmp_path / f"{n}.safetensors")
                                      for n in ("default", "cpu"))  # fmt: skip
    _same(default, explicit)
    assert "device" not in meta


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
@pytest.mark.parametrize("command", ["train", "fix"])
def test_cuda_without_cuda_is_check_devices_one_line(command, tmp_path, data_dir, capsys,
                                                     monkeypatch):  # fmt: skip
    """Refused before the dataset is read, the agent evaluated or anything written."""
    with pytest.raises(UsageError) as refused:
        check_device("cuda")
    argv = {
        "train": ["train", "--env", ENV, "--dataset", data_dir, "--out", "a.safetensors"],
        "fix": ["fix", "FetchReach-v4/ddpg", "--attack", "scr-pgd(eps=0.1, neg=s-g)",
                "--min-return", "25", "--dataset", data_dir, "--out", "a.safetensors"],
    }[command]  # fmt: skip
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--device", "cuda"]) == 2
    err = capsys.readouterr().err
    assert [line for line in err.splitlines() if line.strip()] == [
        f"robustcheck: error: {refused.value}"
    ]
    assert list(tmp_path.iterdir()) == []


def test_train_refuses_a_bad_device_before_any_work(reach_data):
    with pytest.raises(UsageError, match="unknown torch device 'gpu0'"):
        _train("ddpg", reach_data, device="gpu0")


@needs_cuda
@pytest.mark.parametrize("algo", ALGOS)
def test_cuda_training_is_deterministic_and_loads_on_the_cpu(tmp_path, reach_data, algo):
    """Two runs of one seed on CUDA (clean evaluations on CUDA too): the same weights, on
    the device; their checkpoints hold CPU tensors and load on the CPU."""
    runs = []
    for i in range(2):
        out = tmp_path / f"{i}.safetensors"
        got = _train(algo, reach_data, evaluation=CleanEvaluation(ENV, 1, seed=0),
                     checkpoint=Checkpointer(out), device="cuda")  # fmt: skip
        assert {t.device.type for t in got.agent.state_dict().values()} == {"cuda"}
        runs.append((got.agent, out))
    (a, out_a), (b, out_b) = runs
    _same(a.state_dict(), b.state_dict())
    _same(load_tensors(out_a)[0], load_tensors(out_b)[0])  # the trainer's networks too
    loaded, meta = load_agent_file(out_a)
    assert meta["device"] == "cuda"
    _same(loaded.state_dict(), a.state_dict())
    assert {t.device.type for t in loaded.state_dict().values()} == {"cpu"}
    s, g = torch.zeros(2, 10), torch.zeros(2, 3)
    assert loaded.act(s, g).shape == (2, 4)  # acts on the CPU


@needs_cuda
@pytest.mark.parametrize("algo", ["ddpg", "gofar-simsr+sar"])
def test_a_cuda_training_resumed_on_cuda_equals_an_uninterrupted_one(tmp_path, reach_data, algo):
    """The optimiser state follows the parameters onto the device, and the CUDA generator
    (GoFAR's mixing weights, SAR's draws) is restored with the CPU one."""
    full_out, part = tmp_path / "full.safetensors", tmp_path / "part.safetensors"
    full = _train(algo, reach_data, checkpoint=Checkpointer(full_out), device="cuda")
    half = TrainConfig(**{**TINY.__dict__, "epochs": 1})
    _train(algo, reach_data, half, checkpoint=Checkpointer(part), device="cuda")
    assert "rng.cuda" in load_tensors(str(part) + ".state")[0]
    resumed = _train(algo, reach_data, checkpoint=Checkpointer(part, resume=True), device="cuda")
    _same(full.agent.state_dict(), resumed.agent.state_dict())
