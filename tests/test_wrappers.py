"""robustcheck.wrappers.AdversarialObservation: attacked episodes in a user's own loop, a
vector env and stable-baselines3's evaluate_policy, with rc.evaluate's numbers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import robustcheck as rc
from robustcheck import seeding
from robustcheck.envs import discounted_return, goal_task, import_gym
from robustcheck.errors import UsageError
from robustcheck.wrappers import AdversarialObservation

ATTACKS = [
    "uniform(eps=0.1, target=both)",
    "scr-pgd(eps=0.1, target=state, neg=s-g)",
    "sa-fgsm(eps=0.1)",
    "scr-pgd(eps=0.1, target=goal, neg=-s-g, random_start=true)",
]


@pytest.fixture(scope="module")
def zoo_agent():
    return rc.load_agent("FetchReach-v4/ddpg")


def act(agent, obs):
    s = torch.as_tensor(np.asarray(obs["observation"]), dtype=torch.float32)
    g = torch.as_tensor(np.asarray(obs["desired_goal"]), dtype=torch.float32)
    with torch.no_grad():
        return agent.act(s.reshape(-1, s.shape[-1]), g.reshape(-1, g.shape[-1])).numpy()


def user_loop(env, agent, env_id, seeds):
    """The loop a user writes: reset with each episode's seed, act on what the wrapper
    shows, score the true achieved goal with the metric's reward."""
    task = goal_task(env_id)
    returns = []
    for ep_seed in seeds:
        obs, _ = env.reset(seed=int(ep_seed))
        rewards = []
        for _ in range(task.horizon):
            obs, _, terminated, truncated, _ = env.step(act(agent, obs)[0])
            clean = env.clean_observation
            rewards.append(float(task.success(clean["achieved_goal"], clean["desired_goal"])))
            if terminated or truncated:
                break
        returns.append(discounted_return(np.array(rewards + [0.0] * (task.horizon - len(rewards)))))
    return np.array(returns)


@pytest.mark.parametrize("attack", ATTACKS)
def test_wrapped_loop_equals_rc_evaluate_on_the_same_seeds(zoo_agent, attack):
    r = rc.evaluate(zoo_agent, "FetchReach-v4", attack, episodes=3, seeds=[0, 1])
    env = AdversarialObservation(import_gym().make("FetchReach-v4"), zoo_agent, attack)
    assert env.stats_source == r.stats_source
    seeds = np.concatenate([seeding.episode_seeds(s, 3) for s in (0, 1)])
    assert np.array_equal(
        user_loop(env, zoo_agent.agent, "FetchReach-v4", seeds), r.returns.ravel()
    )


def controller() -> torch.nn.Sequential:
    """A PD controller toward the goal on PointMaze (``tests/test_goal_envs.py`` explains it)."""
    gain = torch.tensor([[-5.0, 0, -1, 0, 5, 0], [0, -5, 0, -1, 0, 5]])
    net = torch.nn.Sequential(
        torch.nn.Linear(6, 12), torch.nn.ReLU(), torch.nn.Linear(12, 2), torch.nn.Tanh()
    )
    with torch.no_grad():
        net[0].weight.copy_(torch.cat([torch.eye(6), -torch.eye(6)]))
        net[0].bias.zero_()
        net[2].weight.copy_(torch.cat([gain, -gain], 1))
        net[2].bias.zero_()
    return net


def test_wrapped_loop_equals_rc_evaluate_on_pointmaze():
    agent = rc.agents.from_torch(controller(), 4, 2, 2)
    attack = "uniform(eps=0.3, space=raw)"
    r = rc.evaluate(agent, "PointMaze_UMaze-v3", attack, episodes=3)
    env = AdversarialObservation(import_gym().make("PointMaze_UMaze-v3"), agent, attack)
    got = user_loop(env, agent, "PointMaze_UMaze-v3", seeding.episode_seeds(0, 3))
    assert np.array_equal(got, r.returns.ravel()) and r.mean > 0


def test_a_vector_env_of_wrapped_envs_gives_the_same_numbers(zoo_agent):
    gym = import_gym()
    attack = "uniform(eps=0.1, target=both)"
    r = rc.evaluate(zoo_agent, "FetchReach-v4", attack, episodes=4)
    make = lambda: AdversarialObservation(gym.make("FetchReach-v4"), zoo_agent, attack)  # noqa: E731
    venv = gym.vector.SyncVectorEnv([make] * 4)
    obs, _ = venv.reset(seed=[int(s) for s in seeding.episode_seeds(0, 4)])
    task = goal_task("FetchReach-v4")
    rewards = []
    for _ in range(task.horizon):
        obs, _, _, _, _ = venv.step(act(zoo_agent.agent, obs))
        clean = [e.clean_observation for e in venv.envs]
        ag = np.stack([c["achieved_goal"] for c in clean])
        g = np.stack([c["desired_goal"] for c in clean])
        rewards.append(task.success(ag, g))
    assert np.array_equal(discounted_return(np.stack(rewards, 1)), r.returns.ravel())


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_sb3_evaluate_policy_runs_attacked_episodes(tmp_path):
    """An SB3 model evaluated by SB3's own evaluate_policy behind the wrapper: its episode
    rewards are the env's, on the episodes rc.evaluate runs (same seeds, same attack)."""
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    gym = import_gym()
    model = sb3.TD3("MultiInputPolicy", gym.make("FetchReach-v4"), seed=0, device="cpu")
    model.save(tmp_path / "td3.zip")
    agent = rc.agents.from_sb3(tmp_path / "td3.zip", "FetchReach-v4")
    attack = "scr-pgd(eps=0.1, neg=-s-g)"
    r = rc.evaluate(agent, "FetchReach-v4", attack, episodes=3)
    venv = DummyVecEnv([lambda: AdversarialObservation(gym.make("FetchReach-v4"), agent, attack)])
    sums = []
    for ep_seed in seeding.episode_seeds(0, 3):
        venv.seed(int(ep_seed))
        rewards, lengths = evaluate_policy(model, venv, n_eval_episodes=1, deterministic=True,
                                           return_episode_rewards=True)  # fmt: skip
        assert lengths == [50]
        sums.append(rewards[0])
    # the metric's reward is the sparse reward + 1: undiscounted, Σ r_t = env return + 50
    assert np.array_equal(np.array(sums) + 50, _undiscounted(agent, attack))
    assert r.returns.shape == (1, 3)


def _undiscounted(agent, attack):
    """Σ_t r_t of rc.evaluate's episodes (its rewards, not discounted)."""
    from robustcheck.envs import rollout
    from robustcheck.evaluation import with_input_stats

    atk = rc.attacks.parse(attack)
    loaded = with_input_stats(agent, "FetchReach-v4")

    def policy(t, s, g, slots):
        sa, ga = atk.perturb(loaded.agent, torch.as_tensor(s, dtype=torch.float32),
                             torch.as_tensor(g, dtype=torch.float32))  # fmt: skip
        with torch.no_grad():
            return loaded.agent.act(sa, ga).numpy()

    return rollout("FetchReach-v4", seeding.episode_seeds(0, 3), policy).rewards.sum(1)


def test_bad_wrapper_arguments_are_usage_errors(zoo_agent):
    gym = import_gym()
    with pytest.raises(UsageError, match="ensemble"):
        AdversarialObservation(gym.make("FetchReach-v4"), zoo_agent, "worst(eps=0.1)")
    with pytest.raises(UsageError, match="does not fit FetchPush-v4"):
        AdversarialObservation(gym.make("FetchPush-v4"), zoo_agent, "uniform(eps=0.1)")
    no_critic = rc.agents.from_torch(torch.nn.Sequential(torch.nn.Linear(13, 8), torch.nn.ReLU(),
                                                         torch.nn.Linear(8, 4)), 10, 3)  # fmt: skip
    with pytest.raises(UsageError, match="needs a critic"):
        AdversarialObservation(gym.make("FetchReach-v4"), no_critic, "sa-pgd(eps=0.1)")
    with pytest.raises(UsageError, match="not a goal-conditioned env"):
        AdversarialObservation(gym.make("CartPole-v1"), zoo_agent, "uniform(eps=0.1)")
