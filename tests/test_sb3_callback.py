"""RobustnessEvalCallback: attacked evaluations during a real (tiny) SB3 training run."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

import robustcheck as rc
from robustcheck.envs import import_gym
from robustcheck.errors import UsageError

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3.common.logger import configure  # noqa: E402

from robustcheck.integrations.sb3 import (  # noqa: E402
    BEST_MODEL,
    BEST_VECNORMALIZE,
    RobustnessEvalCallback,
    log_key,
)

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
    (tmp_path / "best").mkdir()
    (tmp_path / "best" / BEST_VECNORMALIZE).write_bytes(b"an earlier run's")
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
    assert (tmp_path / "best" / BEST_MODEL).is_file()
    assert not (tmp_path / "best" / BEST_VECNORMALIZE).exists()  # not this model's: gone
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


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_the_best_model_is_saved_with_that_moments_vecnormalize_statistics(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from robustcheck import agents

    venv = VecNormalize(DummyVecEnv([lambda: import_gym().make("FetchReach-v4")]))
    model = sb3.TD3("MultiInputPolicy", venv, learning_starts=40, train_freq=20,
                    gradient_steps=2, policy_kwargs={"net_arch": [32, 32]}, seed=0,
                    device="cpu")  # fmt: skip
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    # the first evaluation is the best and the last: the statistics stop moving there
    cb = RobustnessEvalCallback(ATTACKS[1:], eval_freq=50, episodes=1, stop_at_return=-1e9,
                                best_model_save_path=tmp_path / "best")  # fmt: skip
    model.learn(500, callback=cb)
    assert model.num_timesteps == 50
    pkl = tmp_path / "best" / BEST_VECNORMALIZE
    stats = agents.read_vecnormalize(pkl)  # robustcheck's own reader: nothing unpickled
    for key, rms in venv.obs_rms.items():
        np.testing.assert_array_equal(stats.mean[key], rms.mean)
        np.testing.assert_array_equal(stats.var[key], rms.var)
    # the pair acts as the model did: on raw observations, SB3's on normalised ones
    best = agents.from_sb3(tmp_path / "best" / BEST_MODEL, "FetchReach-v4", vecnormalize=pkl)
    env = import_gym().make("FetchReach-v4")
    obs, _ = env.reset(seed=3)
    obs = {k: v[None] for k, v in obs.items()}
    want, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    s, g = (torch.as_tensor(obs[k]) for k in ("observation", "desired_goal"))
    np.testing.assert_allclose(best.act(s, g).detach().numpy(), want, atol=1e-5, rtol=0)


class _MyActivation(torch.nn.SiLU):  # a user's class: the checkpoint format cannot record it
    pass


def test_a_model_the_callback_cannot_convert_is_refused_before_training(tmp_path):
    env = import_gym().make("FetchReach-v4")
    ppo = sb3.PPO("MultiInputPolicy", env, n_steps=64, batch_size=64, device="cpu", seed=0)
    cb = RobustnessEvalCallback(ATTACKS, eval_freq=10_000, best_model_save_path=tmp_path / "b")
    with pytest.raises(UsageError) as e:
        ppo.learn(128, callback=cb)
    message = str(e.value)
    assert "is a PPO model (on-policy)" in message and "TD3, DDPG, SAC and TQC" in message
    assert "robustcheck-sb3-" not in message and "model.zip" not in message  # no temp file
    assert ppo.num_timesteps == 0 and not (tmp_path / "b").exists()  # refused at the start

    sac = sb3.SAC("MultiInputPolicy", env, buffer_size=100, device="cpu", seed=0,
                  policy_kwargs={"net_arch": [8], "activation_fn": _MyActivation})  # fmt: skip
    with pytest.raises(UsageError, match="the model being trained: activation_fn") as e:
        sac.learn(64, callback=RobustnessEvalCallback(ATTACKS, eval_freq=10_000))
    assert "model.zip" not in str(e.value) and sac.num_timesteps == 0
