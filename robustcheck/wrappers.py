"""Attacks as a Gymnasium wrapper: the adversary between an env and the agent acting in it.

:class:`AdversarialObservation` applies any attack spec to the observations an agent
sees, so attacked episodes run wherever observations flow: stable-baselines3's
``evaluate_policy``, a user's own loop, or a vector env of wrapped envs
(``gymnasium.vector.SyncVectorEnv([lambda: AdversarialObservation(...), ...])``). The
env itself moves on the true state; rewards, ``terminated``/``truncated`` and ``info``
are the env's own.

Its numbers are :func:`robustcheck.evaluate`'s on the same seeds: the same threat model
(ε in the same space, with the same statistics), and for ``uniform`` (and PGD's random
start) the same per-episode noise stream, keyed by the seed an episode is reset with
(:func:`robustcheck.seeding.uniform_table`); an episode reset without a seed draws its
noise stream's key from the wrapper's own generator (``noise_seed``).

Example:
    >>> import gymnasium as gym
    >>> import robustcheck as rc
    >>> from robustcheck.wrappers import AdversarialObservation
    >>> env = AdversarialObservation(gym.make("FetchReach-v4"), rc.load_agent(
    ...     "FetchReach-v4/ddpg"), "scr-pgd(eps=0.1, neg=s-g)")  # doctest: +SKIP
    >>> obs, info = env.reset(seed=0)  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from robustcheck import seeding
from robustcheck.agent import Agent, InputStats, LoadedAgent
from robustcheck.attacks import Attack, NoAttack, WorstOf, parse
from robustcheck.envs import goal_task
from robustcheck.errors import UsageError
from robustcheck.evaluation import check_compatible, check_device, with_input_stats

__all__ = ["AdversarialObservation"]


class AdversarialObservation(gym.ObservationWrapper):
    """Feed the agent ``(V(s), V(g))`` instead of ``(s, g)`` at every step.

    ``env``: a goal env (dict observation with ``observation``, ``achieved_goal``,
    ``desired_goal``). ``agent``: the agent the attack is crafted against (an
    :class:`~robustcheck.agent.Agent` or a :class:`~robustcheck.agent.LoadedAgent`; for an
    SB3 model, its conversion :func:`robustcheck.agents.from_sb3`). ``attack``: a spec
    string or an :class:`~robustcheck.attacks.Attack` (not an ensemble).

    ``stats``: the ``norm`` space's statistics for an agent without a normaliser
    (default: its seeded clean rollouts, as :func:`robustcheck.evaluate`).
    ``perturb_achieved_goal``: where ``achieved_goal`` is a slice of ``observation``
    (Fetch, PointMaze, HandReach), the agent sees that slice of ``V(s)`` (what a policy
    reading ``achieved_goal`` sees under the threat model); false leaves it clean.
    The clean observation of the last step is ``clean_observation``.
    """

    def __init__(
        self,
        env: gym.Env,
        agent: Agent | LoadedAgent,
        attack: Attack | str,
        *,
        stats: InputStats | None = None,
        perturb_achieved_goal: bool = True,
        noise_seed: int = 0,
        device: str = "cpu",
    ):
        super().__init__(env)
        self.task = goal_task(env)
        self.attack = parse(attack)
        if isinstance(self.attack, WorstOf):
            raise UsageError(
                f"{self.attack} is an ensemble (the lowest return of several attacks): wrap "
                "one of its members, or evaluate it with robustcheck.evaluate"
            )
        loaded = LoadedAgent.of(agent)
        check_compatible(loaded.agent, self.task)
        if self.attack.needs_critic and loaded.agent.q is None:
            raise UsageError(
                f"{self.attack} needs a critic Q(s, g, a) and agent {loaded.name} has none: "
                "use an scr-* or uniform attack, or an agent with a critic"
            )
        if self.attack.space == "norm" and not isinstance(self.attack, NoAttack):
            loaded = with_input_stats(loaded, self.task, stats)
        self.loaded = loaded
        self.stats_source: str | None = loaded.meta.get("stats_source")
        """Where the ``norm`` space's statistics came from (``None``: raw or clean)."""
        self.device = check_device(device)
        self.perturb_achieved_goal = perturb_achieved_goal
        self._rng = np.random.default_rng(noise_seed)
        self._in_dim = self.task.obs_dim + self.task.goal_dim
        self._noise: np.ndarray | None = None
        self._noise_key = 0
        self._t = 0
        self.clean_observation: dict[str, np.ndarray] | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._t = 0
        self._noise = None
        if self.attack.needs_noise:
            self._noise_key = int(seed) if seed is not None else int(self._rng.integers(2**31))
        return self.observation(obs), info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._t += 1
        return self.observation(obs), reward, terminated, truncated, info

    def _noise_row(self) -> torch.Tensor | None:
        if not self.attack.needs_noise:
            return None
        if self._noise is None or self._t >= len(self._noise):
            # a longer table of the same stream starts with the same rows (C order)
            rows = max(self.task.horizon + 1, 2 * self._t + 1)
            keys = np.array([self._noise_key])
            self._noise = seeding.uniform_table(keys, seeding.NOISE, (rows, self._in_dim))[0]
        return torch.from_numpy(self._noise[self._t])[None].to(self.device)

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The perturbed observation (dtypes and the other keys as the env's)."""
        self.clean_observation = observation
        if isinstance(self.attack, NoAttack):
            return observation
        s0, g0 = observation["observation"], observation["desired_goal"]
        s = torch.as_tensor(np.asarray(s0), dtype=torch.float32, device=self.device)[None]
        g = torch.as_tensor(np.asarray(g0), dtype=torch.float32, device=self.device)[None]
        sa, ga = self.attack.perturb(self.loaded.agent, s, g, self._noise_row())
        out = dict(observation)
        out["observation"] = sa[0].detach().cpu().numpy().astype(np.asarray(s0).dtype)
        out["desired_goal"] = ga[0].detach().cpu().numpy().astype(np.asarray(g0).dtype)
        k = self.task.achieved_goal_start
        if self.perturb_achieved_goal and k is not None and self.attack.target != "goal":
            ag = np.asarray(observation["achieved_goal"])
            out["achieved_goal"] = out["observation"][k : k + self.task.goal_dim].astype(ag.dtype)
        return out
