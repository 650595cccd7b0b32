"""RobustnessEvalCallback: attacked evaluations during a real (tiny) SB3 training run."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import robustcheck as rc
from robustcheck.envs import import_gym
from robustcheck.errors import UsageError

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3.common.logger import configure  # noqa: E402

from robustcheck.integrations.sb3 import RobustnessEvalCallback, log_key  # noqa: E402

ATTACKS = ["scr-pgd(eps=0.1, neg=s-g)", "uniform(eps=0.1)"]


def tiny_td3(tmp_path, formats=("csv",), **make):
    model = sb3.TD3(
        "MultiInputPolicy",
        import_gym().make("FetchReach-v4", **make),
        learning_starts=40,
        train_freq=20,
        gradient_steps=2,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    model.set_logger(configure(str(tmp_path / "log"), list(formats)))
    return model


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_callback_logs_attacked_returns_and_keeps_the_best_model(tmp_path, capsys):
    model = tiny_td3(tmp_path, formats=("csv", "stdout"))
    cb = RobustnessEvalCallback(ATTACKS, eval_freq=50, episodes=2,
                                best_model_save_path=tmp_path / "best")  # fmt: skip
    model.learn(150, callback=cb)
    # SB3's stdout table (36-character keys): the clean and worst returns, nothing cut
    shown = capsys.readouterr().out
    assert "worst/return" in shown and "clean/return" in shown and "scr-pgd" not in shown
    assert [t for t, _ in cb.evaluations] == [50, 100, 150]
    rows = list(csv.DictReader((tmp_path / "log" / "progress.csv").open()))
    keys = {k for row in rows for k, v in row.items() if v != ""}
    for label in ["clean", *(log_key(a) for a in ATTACKS), "worst"]:
        assert f"robustness/{label}/return" in keys
    assert "robustness/scr-pgd_eps_0.1_target_state_neg_s-g/success" in keys
    assert (tmp_path / "best" / "best_robust_model.zip").is_file()
    assert cb.best_return == max(w for _, w in cb.evaluations)
    # the numbers are rc.evaluate's on the model as it was at the last evaluation
    last = cb.last_results[str(rc.attacks.parse(ATTACKS[0]))]
    again = rc.evaluate(cb.agent(), "FetchReach-v4", ATTACKS[0], episodes=2)
    assert np.array_equal(last.returns, again.returns)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_callback_stops_training_at_the_threshold(tmp_path):
    model = tiny_td3(tmp_path, max_episode_steps=20)
    cb = RobustnessEvalCallback(ATTACKS[:1], eval_freq=50, episodes=1, stop_at_return=0.0)
    model.learn(500, callback=cb)
    assert len(cb.evaluations) == 1 and model.num_timesteps == 50
    assert cb.task.horizon == 20  # the training env's TimeLimit, not the registered 50
    assert cb.last_results[str(rc.attacks.parse(ATTACKS[0]))].horizon == 20


def test_bad_callback_arguments_are_usage_errors():
    with pytest.raises(UsageError, match="eval_freq"):
        RobustnessEvalCallback(ATTACKS, eval_freq=-1)
    with pytest.raises(UsageError, match="unknown attack"):
        RobustnessEvalCallback(["fgsm(eps=0.1)"])
    with pytest.raises(UsageError, match="at least one attack"):
        RobustnessEvalCallback([])
