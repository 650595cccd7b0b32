"""Robustness monitoring inside a stable-baselines3 training run, and an attacked
``evaluate_policy`` through the Gymnasium wrapper.

``RobustnessEvalCallback`` evaluates the model every ``eval_freq`` steps, clean and under
each attack, logs ``robustness/<attack>/return`` to SB3's logger (tensorboard, csv, …),
saves the best robust model and can stop training at a return threshold. The run here is
tiny (300 steps on FetchReach, ~5 s) so it stays a CI example; for a real run raise the
budget and point ``tensorboard_log`` at a directory.

Run it alone: ``pytest examples/test_sb3_callback.py``.
"""

import pytest

sb3 = pytest.importorskip("stable_baselines3")  # pip install "pytest-robustcheck[sb3]"

import gymnasium as gym  # noqa: E402
import gymnasium_robotics  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402

import robustcheck as rc  # noqa: E402
from robustcheck.integrations.sb3 import RobustnessEvalCallback  # noqa: E402
from robustcheck.wrappers import AdversarialObservation  # noqa: E402

gym.register_envs(gymnasium_robotics)
ENV = "FetchReach-v4"
ATTACKS = ["uniform(eps=0.1)", "scr-pgd(eps=0.1, neg=s-g)"]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_train_td3_with_robustness_monitoring(tmp_path):
    model = sb3.TD3(
        "MultiInputPolicy",
        gym.make(ENV),
        learning_starts=100,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        device="cpu",
    )
    monitor = RobustnessEvalCallback(
        ATTACKS,
        eval_freq=100,  # every 100 steps (2 episodes of FetchReach)
        episodes=2,
        best_model_save_path=tmp_path / "best",  # best_robust_model.zip: the best worst case
        verbose=1,
    )
    model.learn(300, callback=monitor)
    assert len(monitor.evaluations) == 3
    assert (tmp_path / "best" / "best_robust_model.zip").is_file()

    # The trained model under attack in SB3's own evaluation loop: the wrapper feeds the
    # policy V(s), V(g); the env moves on the true state. The attack is crafted against
    # the model's robustcheck conversion (what the callback evaluated).
    agent = monitor.agent()
    attacked = AdversarialObservation(gym.make(ENV), agent, ATTACKS[1])
    rewards, lengths = evaluate_policy(model, attacked, n_eval_episodes=2, deterministic=True,
                                       return_episode_rewards=True)  # fmt: skip
    assert lengths == [50, 50] and all(-50 <= r <= 0 for r in rewards)
    result = rc.evaluate(agent, ENV, ATTACKS[1], episodes=2)  # the same threat model
    assert 0 <= result.mean <= result.max_return
