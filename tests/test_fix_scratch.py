"""``fix --from-scratch``: the defence trained from scratch with the agent's recorded
recipe when fine-tuning cannot fix it, on a small real GCSL FetchReach agent trained by
the test; no epoch judged before SAReg's ε ramp ends; a kill and ``--resume`` give the
same agent as an uninterrupted run; agents without a recipe are refused."""

from __future__ import annotations

import json
import struct

import pytest
import torch

from robustcheck.agent import GCAgent
from robustcheck.algos.checkpointer import Checkpointer
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.training import WarmStart, train
from robustcheck.checkpoint import load_tensors
from robustcheck.cli import main
from robustcheck.data.dataset import load_dataset, save_dataset
from robustcheck.defenses.registry import get_algorithm
from robustcheck.errors import UsageError
from robustcheck.fix import FixConfig, Requirement, fix_agent, work_dir
from robustcheck.fix.scratch import scratch_recipe

SA = "sa-pgd(eps=0.1, target=state)"
RUN = ["--seeds", "0", "--episodes", "2", "--workers", "1", "--threads", "1"]
TINY = ["--cycles", "2", "--batches", "5", "--batch-size", "128", "--critic-updates", "20"]


@pytest.fixture(scope="module")
def parent(tmp_path_factory, reach_episodes):
    """GCSL on 40 real random-policy FetchReach episodes: 4 epochs × 10 updates, an
    evaluation critic of 50 TD updates (the recorded recipe --from-scratch trains with).
    The training loop itself, since ``train``'s CLI keeps the critic's 8000 updates."""
    root = tmp_path_factory.mktemp("scratch")
    data_dir = root / "reach-40"
    save_dataset(data_dir, reach_episodes, "FetchReach-v4", recipe={"env_id": "FetchReach-v4"})
    out = root / "gcsl.safetensors"
    cfg = TrainConfig(epochs=4, cycles=2, batches=5, batch_size=128, eval_episodes=2,
                      eval_critic_updates=50)  # fmt: skip
    data = load_dataset(str(data_dir), "FetchReach-v4")
    train(get_algorithm("gcsl"), data, "FetchReach-v4", cfg, checkpoint=Checkpointer(out))
    return str(out)


@pytest.mark.slow
def test_a_fix_that_fine_tuning_cannot_make_trains_the_defence_from_scratch(
    capsys, tmp_path, parent
):
    """A threshold no 40-episode agent meets: fine-tuning ends not fixed, then SAReg is
    trained from scratch on the recorded recipe (4 epochs; ε ramps over updates 1/2..3/4,
    so only epoch 4 may be judged) and re-verified; both stages are reported. A run
    killed in the second stage resumes to the same outcome."""
    out = tmp_path / "hard.safetensors"
    outputs = ["--json", str(tmp_path / "fix.json"), "--plot", str(tmp_path / "fix.png")]
    code = main(["fix", parent, "--attack", SA, "--min-return", "25", *RUN, *TINY,
                 "--budget", "1", "--from-scratch", "--out", str(out), *outputs])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1, err
    doc = json.loads((tmp_path / "fix.json").read_text())
    assert [s["stage"] for s in doc["stages"]] == ["fine-tuning", "from scratch"]
    assert [s["algo"] for s in doc["stages"]] == ["gcsl+sareg", "gcsl+sareg"]
    scratch = doc["stages"][1]
    assert scratch["epochs"] == 4 and scratch["selected_epoch"] == 3  # the one settled epoch
    # each stage keeps its own epoch log; the outcome's is the kept stage's
    assert [len(s["log"]) for s in doc["stages"]] == [1, 4]
    assert next(s["log"] for s in doc["stages"] if s["stage"] == doc["stage"]) == doc["log"]
    assert "training gcsl+sareg from scratch" in err and "from epoch 4" in err
    assert doc["from_scratch"] is None  # it ran: no command to suggest
    assert not work_dir(out).exists()
    if doc["epochs"] == 4:  # the log of the better stage, from scratch: nothing judged
        # while ε was ramping
        assert [r.get("eval_return") is None for r in doc["log"]] == [True] * 3 + [False]
    if doc["out"]:  # the better attempt, from the stage the outcome names
        meta = load_tensors(doc["out"])[1]
        assert meta["fix"]["stage"] == doc["stage"]
        assert meta["fix"]["stages"] == doc["stages"]
        if doc["stage"] == "from scratch":  # its provenance: the schedule it trained with
            assert meta["fix"]["sareg"]["ramp"] == [0.5, 0.75]
    else:
        assert doc["why_nothing_written"]
    png = (tmp_path / "fix.png").read_bytes()  # one panel per stage, side by side
    width, height = struct.unpack(">II", png[16:24])
    assert png[:4] == b"\x89PNG" and width > 2.5 * height

    # killed in the training from scratch (after the fine-tuning finished), then resumed:
    # the same stages, numbers and verdict as the uninterrupted run above
    def kill_in_scratch_epoch_3(done, total, row):
        if total == 4 and done == 3:
            raise _Killed

    reqs = [Requirement(SA, 25.0, (0,), 2)]
    cfg = FixConfig(budget=1, cycles=2, batches=5, batch_size=128, critic_updates=20,
                    from_scratch="fallback")  # fmt: skip
    again = tmp_path / "again.safetensors"
    with pytest.raises(_Killed):
        fix_agent(parent, reqs, again, cfg, workers=1, on_epoch=kill_in_scratch_epoch_3,
                  say=lambda _: None)  # fmt: skip
    resumed = fix_agent(parent, reqs, again, cfg, workers=1, resume=True, say=lambda _: None)
    assert _untimed(resumed.to_dict()["stages"]) == _untimed(doc["stages"])
    assert (resumed.status, resumed.stage) == (doc["status"], doc["stage"])


class _Killed(Exception):
    pass


def _untimed(stages):
    """Stage summaries with their epochs' wall times aside (runs differ in those only)."""
    return [{**s, "log": [r | {"train_s": 0} for r in s["log"]]} for s in stages]


@pytest.mark.slow  # (three fixes from scratch: 2-4 min)
def test_a_killed_training_from_scratch_resumes_to_the_same_agent(tmp_path, parent):
    """``from_scratch="only"`` with SCAA under an SA requirement: every epoch is judged,
    with a selection critic the GCSL agent borrows (fitted at the first epoch, refitted
    warm after). Killed in epoch 3 and resumed, the result equals an uninterrupted run's."""
    reqs = [Requirement(SA, 25.0, (0,), 2)]
    cfg = FixConfig(defense="scaa", from_scratch="only", critic_updates=20)
    opts = dict(workers=1, say=lambda _: None)
    whole = fix_agent(parent, reqs, tmp_path / "a.safetensors", cfg, **opts)

    def kill_in_epoch_3(done, total, row):
        if done == 3:
            raise _Killed

    b = tmp_path / "b.safetensors"
    with pytest.raises(_Killed):
        fix_agent(parent, reqs, b, cfg, on_epoch=kill_in_epoch_3, **opts)
    assert work_dir(b).exists() and not b.exists()
    resumed = fix_agent(parent, reqs, b, cfg, resume=True, **opts)
    assert [s.stage for s in whole.stages] == ["from scratch"]
    assert whole.log[0].eval_return is not None  # SCAA has no schedule: epoch 1 is judged
    assert [r.to_dict() | {"train_s": 0} for r in resumed.log] == [
        r.to_dict() | {"train_s": 0} for r in whole.log
    ]
    assert resumed.after == whole.after and resumed.status == whole.status
    if whole.out:
        ta, tb = load_tensors(whole.out)[0], load_tensors(resumed.out)[0]
        assert ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)
        assert load_tensors(whole.out)[1]["critic"].startswith("evaluation critic")


def test_a_fresh_agent_takes_the_given_normaliser(reach_data):
    src = GCAgent(reach_data.obs.shape[-1], reach_data.g.shape[-1], reach_data.actions.shape[-1])
    src.s_norm.mean.fill_(0.5)
    src.g_norm.std.fill_(2.0)
    cfg = TrainConfig(epochs=1, cycles=1, batches=1, batch_size=32)
    out = train(get_algorithm("gcsl"), reach_data, "FetchReach-v4", cfg, callbacks=[],
                normalizer=src)  # fmt: skip
    assert torch.equal(out.agent.s_norm.mean, src.s_norm.mean)
    assert torch.equal(out.agent.g_norm.std, src.g_norm.std)
    fitted = train(get_algorithm("gcsl"), reach_data, "FetchReach-v4", cfg, callbacks=[])
    assert not torch.equal(fitted.agent.s_norm.mean, src.s_norm.mean)
    with pytest.raises(ValueError, match="warm start"):
        train(get_algorithm("gcsl"), reach_data, "FetchReach-v4", cfg, callbacks=[],
              warm_start=WarmStart(src), normalizer=src)  # fmt: skip


def test_only_agents_robustcheck_trained_have_a_recipe():
    assert scratch_recipe({"train": {"epochs": 7, "seed": 3, "new_field": 1}}, "a").epochs == 7
    # as long as the agent's own run, early stopping included; never longer than its config
    assert scratch_recipe({"train": {"epochs": 100}, "epochs_done": 23}, "a").epochs == 23
    assert scratch_recipe({"train": {"epochs": 100}, "epochs_done": 100}, "a").epochs == 100
    with pytest.raises(UsageError, match="made by a fix"):
        scratch_recipe({"train": {}, "fix": {"status": "fixed"}, "parent": {"name": "p"}}, "h")
    with pytest.raises(UsageError, match="no training recipe"):
        scratch_recipe({}, "torch actor")
    with pytest.raises(UsageError, match="unreadable"):
        scratch_recipe({"train": {"epochs": 0}}, "a")


def test_the_mode_is_validated_and_old_plans_stay_resumable():
    assert "from_scratch" not in FixConfig().to_dict()  # plans before the option resume
    assert FixConfig(from_scratch="fallback").to_dict()["from_scratch"] == "fallback"
    with pytest.raises(UsageError, match=r"from_scratch .always.: choose never, fallback, only"):
        FixConfig(from_scratch="always")


def test_a_restored_selection_critic_is_saved_again_until_it_is_used():
    """Resumed with more epochs before the first one judged, a run saves its state again
    before the selection critic is rebuilt: the restored tensors must stay in it."""
    from robustcheck.fix.callbacks import SELECTION_CRITIC, FixEvaluation

    saved = {SELECTION_CRITIC + "net.0.weight": torch.ones(2, 3)}
    ev = FixEvaluation(evaluator=None, name="a", refit_critic_updates=5)  # type: ignore[arg-type]
    assert ev.state() == ({}, {})
    ev.restore({**saved, "best.x": torch.zeros(1)}, {})
    tensors, _ = ev.state()
    assert tensors.keys() == saved.keys() and torch.equal(*tensors.values(), *saved.values())
