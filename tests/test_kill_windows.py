"""A ``train`` or a ``fix`` stopped in any window (Ctrl-C: ``KeyboardInterrupt`` raised at
that point, in process) resumes, or starts over cleanly, to weights bit-identical to an
uninterrupted run's. The windows: a fix's plan, its first epoch (no resume state yet), a
later epoch, its final write (before and after the result is written); a training's first
epoch, a later one and its final write. ``test_fix.py`` also SIGKILLs a fix in a later
epoch from outside."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
import torch

import robustcheck as rc
from robustcheck.algos.callbacks import TrainCallback, default_callbacks
from robustcheck.algos.checkpointer import Checkpointer
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.registry import BASE_SPECS
from robustcheck.algos.training import train
from robustcheck.checkpoint import load_tensors
from robustcheck.data.dataset import Transitions, save_dataset
from robustcheck.errors import UsageError
from robustcheck.fix import FixConfig, Requirement, best_attempt_path, work_dir

ENV = "FetchReach-v4"
# 31 is attainable in principle (< 31.8) but not in 3 tiny epochs: the fix runs all three
# and keeps its best attempt (measured: it improves on the input)
REQ = Requirement("scr-pgd(eps=0.1, neg=s-g)", 31.0, episodes=2)
CFG = FixConfig(budget=3, cycles=2, batches=5, batch_size=128)


class Stop(KeyboardInterrupt):
    """Ctrl-C at a chosen point."""


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return load_tensors(path)[0]


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


# -- fix ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory, reach_episodes):
    path = tmp_path_factory.mktemp("data") / "reach-40"
    save_dataset(path, reach_episodes, ENV, recipe={"env_id": ENV})
    return str(path)


def _fix(out: Path, data: str, resume: bool = False, on_epoch=None):
    return rc.fix_agent("FetchReach-v4/ddpg", [REQ], out, CFG, dataset=data, resume=resume,
                        workers=1, say=lambda _: None, on_epoch=on_epoch)  # fmt: skip


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, data_dir):
    out = tmp_path_factory.mktemp("full") / "h.safetensors"
    outcome = _fix(out, data_dir)
    assert outcome.status == "not fixed" and outcome.out == str(best_attempt_path(out))
    return outcome, _weights(best_attempt_path(out))


def _stop_at_epoch(k: int) -> Callable[..., None]:
    def hook(done: int, total: int, row) -> None:
        if done == k:
            raise Stop

    return hook


@pytest.mark.slow
@pytest.mark.parametrize("window", ["plan", "first epoch", "later epoch", "write", "tidy up"])
def test_a_fix_stopped_in_any_window_ends_as_if_never_stopped(
    window, tmp_path, monkeypatch, data_dir, uninterrupted
):
    import robustcheck.fix.workdir as workdir

    full, full_weights = uninterrupted
    out = tmp_path / "h.safetensors"
    hook = None
    if window == "plan":  # the plan is built but not yet renamed into place
        monkeypatch.setattr(workdir.os, "replace", lambda *a: (_ for _ in ()).throw(Stop()))
    elif window == "first epoch":  # no resume state saved yet
        hook = _stop_at_epoch(1)
    elif window == "later epoch":
        hook = _stop_at_epoch(2)
    elif window == "write":  # the result not yet written
        monkeypatch.setattr(workdir, "save_agent", lambda *a, **k: (_ for _ in ()).throw(Stop()))
    else:  # written, the work directory not yet removed
        monkeypatch.setattr(workdir.shutil, "copyfile", lambda *a: (_ for _ in ()).throw(Stop()))
    with pytest.raises(Stop):
        _fix(out, data_dir, on_epoch=hook)
    monkeypatch.undo()
    assert not out.exists()
    assert best_attempt_path(out).exists() == (window == "tidy up")
    if window == "plan":
        assert not work_dir(out).exists()  # nothing to resume: a fresh start is clean
        with pytest.raises(UsageError, match="nothing to resume"):
            _fix(out, data_dir, resume=True)
        done = _fix(out, data_dir)
    else:
        assert work_dir(out).exists()
        with pytest.raises(UsageError, match="--resume"):
            _fix(out, data_dir)  # a fresh start would lose the work: refused
        done = _fix(out, data_dir, resume=True)
    assert done.status == full.status and not work_dir(out).exists()
    assert [c.mean for c in done.after] == [c.mean for c in full.after]

    # the whole report, as the uninterrupted fix gave it (a resume that only finished
    # reads it back from the checkpoint and its log)
    def report(o):  # (timings and the output's directory aside)
        d = {k: v for k, v in o.to_dict().items() if k not in ("out", "wall_s")}
        d["from_scratch"] = d["from_scratch"].replace(str(Path(o.out).parent), "DIR")
        stages = [{**st, "log": untimed(st["log"])} for st in d["stages"]]
        return {**d, "log": untimed(d["log"]), "stages": stages}

    def untimed(log):
        return [{k: v for k, v in r.items() if k != "train_s"} for r in log]

    assert report(done) == report(full)
    _same(_weights(best_attempt_path(out)), full_weights)
    assert Path(str(best_attempt_path(out)) + ".log.csv").exists()


# -- train ----------------------------------------------------------------------------------

TINY = TrainConfig(epochs=3, cycles=2, batches=3, batch_size=64, eval_critic_updates=4)


class NoEval(TrainCallback):
    def on_epoch_end(self, run, row):
        row.eval_return, row.eval_success = 0.0, 0.0


class StopAt(TrainCallback):
    """Ctrl-C at the end of epoch ``k`` (before the checkpointer saves it)."""

    def __init__(self, k: int):
        self.k = k

    def on_epoch_end(self, run, row):
        if row.epoch == self.k:
            raise Stop


def _train(out: Path, data, resume: bool = False, *extra):
    cbs = default_callbacks(ENV, TINY, *extra, evaluation=NoEval())
    return train(BASE_SPECS["ddpg"], data, ENV, TINY, callbacks=cbs,
                 checkpoint=Checkpointer(out, resume=resume))  # fmt: skip


@pytest.mark.parametrize("window", ["first epoch", "later epoch", "final write"])
def test_a_training_stopped_in_any_window_ends_as_if_never_stopped(
    window, tmp_path, monkeypatch, reach_episodes
):
    data = Transitions.from_episodes(reach_episodes)
    _train(tmp_path / "full.safetensors", data)
    out = tmp_path / "part.safetensors"
    if window == "final write":
        monkeypatch.setattr(Checkpointer, "finish", lambda *a: (_ for _ in ()).throw(Stop()))
        with pytest.raises(Stop):
            _train(out, data)
        monkeypatch.undo()
    else:
        with pytest.raises(Stop):
            _train(out, data, False, StopAt(0 if window == "first epoch" else 1))
    if window == "first epoch":
        assert not out.exists()  # nothing saved: resuming is refused, starting over is clean
        with pytest.raises(UsageError, match="nothing to resume"):
            _train(out, data, True)
        _train(out, data)
    else:
        assert out.exists() and load_tensors(out)[1]["finished"] is False  # a snapshot
        _train(out, data, True)
    assert load_tensors(out)[1]["finished"] is True
    _same(_weights(out), _weights(tmp_path / "full.safetensors"))
