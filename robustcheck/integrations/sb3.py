"""Robustness monitoring where users train: a stable-baselines3 callback.

:class:`RobustnessEvalCallback` evaluates the model being trained every ``eval_freq``
steps, clean and under each attack, with :func:`robustcheck.evaluate` (the paper's
metric, seeded episodes, the batched attacks), logs the numbers to SB3's logger (so they
reach tensorboard, csv or stdout, whatever the model logs to), keeps the best robust model
and can stop training once the agent is robust enough.

The model is converted as ``robustcheck import`` converts a saved one
(:func:`robustcheck.agents.from_sb3`, VecNormalize statistics included): TD3, DDPG, SAC
and sb3-contrib TQC with a ``MultiInputPolicy`` on a goal env. The conversion is tried
once when training starts, so a model it cannot convert (a PPO, a custom activation) is
refused before the first step, not at the first evaluation.

Logged keys (``prefix`` default ``robustness``), each at the model's ``num_timesteps``:

* ``robustness/clean/return``, ``robustness/clean/success``;
* ``robustness/<attack>/return``, ``robustness/<attack>/success`` per attack, ``<attack>``
  the spec with every character but ``A-Za-z0-9_.-`` replaced by ``_``
  (``scr-pgd_eps_0.1_target_state_neg_s-g``);
* ``robustness/worst/return``: the lowest attacked mean return, what ``stop_at_return``
  and the best model are judged by.

The per-attack keys go to tensorboard, csv and json; SB3's stdout table (``verbose=1``)
shows the clean and worst keys only, as it cuts keys to 36 characters.

Example:
    >>> from stable_baselines3 import TD3  # doctest: +SKIP
    >>> cb = RobustnessEvalCallback(["scr-pgd(eps=0.1, neg=s-g)"], eval_freq=5_000,
    ...                             episodes=5, best_model_save_path="runs/best")  # doctest: +SKIP
    >>> TD3("MultiInputPolicy", env).learn(50_000, callback=cb)  # doctest: +SKIP
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback

from robustcheck.agent import LoadedAgent
from robustcheck.agents import from_sb3
from robustcheck.attacks import Attack, parse
from robustcheck.envs import EnvLike, beyond_registered, goal_task
from robustcheck.errors import CheckpointError, UsageError
from robustcheck.evaluation import Result, evaluate

__all__ = ["BEST_MODEL", "BEST_VECNORMALIZE", "RobustnessEvalCallback", "log_key"]

BEST_MODEL = "best_robust_model.zip"
"""The file name of the best robust model in ``best_model_save_path``."""
BEST_VECNORMALIZE = "best_robust_model_vecnormalize.pkl"
"""The file name of its VecNormalize statistics (saved with it when training uses one)."""


def log_key(attack: Attack | str) -> str:
    """The logger key part of an attack: its spec with characters tensorboard does not keep
    replaced by ``_``.

    Example:
        >>> log_key("scr-pgd(eps=0.1, neg=s-g)")
        'scr-pgd_eps_0.1_target_state_neg_s-g'
    """
    return re.sub(r"[^A-Za-z0-9_.\-]+", "_", str(parse(attack))).strip("_")


class RobustnessEvalCallback(BaseCallback):
    """Evaluate the training model under ``attacks`` every ``eval_freq`` calls.

    Args:
        attacks: attack specs (or :class:`~robustcheck.attacks.Attack` objects).
        eval_freq: evaluate every this many callback calls (SB3 steps of the vector env;
            ``0``: only at the end of training).
        env: the goal env to evaluate on (an id, a :class:`~robustcheck.envs.GoalTask`, a
            factory or an env object); default: the training env's registered id and kwargs.
        env_kwargs: ``make`` kwargs of ``env`` when it is an id.
        episodes, seeds: the evaluation protocol (each seed gives ``episodes`` episodes).
        stop_at_return: stop training once the worst attacked mean return is at least this.
        best_model_save_path: a directory; whenever the worst attacked return improves,
            the model is saved there as ``best_robust_model.zip``, and, when it trains
            behind ``VecNormalize``, that moment's statistics as
            ``best_robust_model_vecnormalize.pkl`` (``VecNormalize.save``; what
            ``robustcheck import --vecnormalize`` and ``VecNormalize.load`` read).
        clean: also evaluate without attack (logged under ``clean``).
        prefix: first part of the logged keys.
        workers: threads stepping the envs (``None``: one per core).
        verbose: 1 prints one line per evaluation.

    After each evaluation ``last_results`` maps ``clean`` and every attack spec to its
    :class:`~robustcheck.evaluation.Result`; ``evaluations`` keeps ``(timesteps, worst
    return)`` for each one; ``best_return`` is the best worst-case return so far.
    """

    def __init__(
        self,
        attacks: Sequence[Attack | str] = ("scr-pgd(eps=0.1, neg=s-g)",),
        *,
        eval_freq: int = 10_000,
        env: EnvLike | None = None,
        env_kwargs: Mapping[str, Any] | None = None,
        episodes: int = 10,
        seeds: Sequence[int] = (0,),
        stop_at_return: float | None = None,
        best_model_save_path: str | Path | None = None,
        clean: bool = True,
        prefix: str = "robustness",
        workers: int | None = None,
        verbose: int = 0,
    ):
        super().__init__(verbose)
        if isinstance(attacks, (str, Attack)):
            attacks = [attacks]
        self.attacks = [parse(a) for a in attacks]
        if not self.attacks:
            raise UsageError("RobustnessEvalCallback needs at least one attack spec")
        if not isinstance(eval_freq, int) or isinstance(eval_freq, bool) or eval_freq < 0:
            raise UsageError(f"eval_freq must be an integer ≥ 0, got {eval_freq!r}")
        if stop_at_return is not None and not stop_at_return == stop_at_return:
            raise UsageError("stop_at_return must be a number, got NaN")
        if episodes < 1 or not list(seeds):
            raise UsageError("give at least one episode and one evaluation seed")
        self.eval_freq = eval_freq
        self.env, self.env_kwargs = env, env_kwargs
        self.episodes, self.seeds = int(episodes), [int(s) for s in seeds]
        self.stop_at_return = stop_at_return
        self.best_model_save_path = (
            None if best_model_save_path is None else Path(best_model_save_path)
        )
        self.clean = clean
        self.prefix = prefix
        self.workers = workers
        self.task: Any = None
        self.last_results: dict[str, Result] = {}
        self.evaluations: list[tuple[int, float]] = []
        self.best_return = -float("inf")

    # -- SB3 hooks ---------------------------------------------------------------------------
    def _init_callback(self) -> None:
        if self.env is not None:
            self.task = goal_task(self.env, self.env_kwargs)
        else:
            self.task = goal_task(*self._training_env())
        # a model that does not convert: refused now (nothing made), not at the first evaluation
        self.agent()
        if self.best_model_save_path is not None:
            self.best_model_save_path.mkdir(parents=True, exist_ok=True)

    def _on_step(self) -> bool:
        if self.eval_freq and self.n_calls % self.eval_freq == 0:
            return self.evaluate_now()
        return True

    def _on_training_end(self) -> None:
        if not self.eval_freq:
            self.evaluate_now()

    # -- the evaluation ----------------------------------------------------------------------
    def _training_env(self) -> tuple[str, dict[str, Any] | None]:
        """The training env's registered id and its kwargs beyond the registered ones."""
        spec = self.training_env.get_attr("spec", [0])[0]
        if spec is None:
            raise UsageError(
                "the training env has no registered spec: pass env= (an id, a factory or an "
                "env object) to RobustnessEvalCallback"
            )
        known = gym.spec(spec.id) if spec.id in gym.registry else None
        extra = beyond_registered(spec.id, spec.kwargs)
        # (a TimeLimit given to make is the spec's attribute, not one of its kwargs)
        if spec.max_episode_steps is not None and (
            known is None or spec.max_episode_steps != known.max_episode_steps
        ):
            extra["max_episode_steps"] = spec.max_episode_steps
        return str(spec.id), extra or None

    def agent(self) -> LoadedAgent:
        """The model as it is now, as a robustcheck agent (through a temporary zip, the
        path ``robustcheck import`` takes).

        Raises :class:`~robustcheck.errors.UsageError` for a model that does not convert
        (an algorithm other than TD3/DDPG/SAC/TQC, an activation or feature extractor
        the format cannot record), naming the model, not the temporary file."""
        with tempfile.TemporaryDirectory(prefix="robustcheck-sb3-") as tmp:
            zip_path = Path(tmp) / "model.zip"
            self.model.save(zip_path)
            vn = self.model.get_vec_normalize_env()
            vn_path = None
            if vn is not None:
                vn_path = Path(tmp) / "vecnormalize.pkl"
                vn.save(str(vn_path))
            try:
                agent = from_sb3(zip_path, self.task, vecnormalize=vn_path)
            except (UsageError, CheckpointError) as e:
                # the temporary file means nothing to the user: name what they gave
                what = "the model being trained"
                text = str(e).replace(str(zip_path), what)
                if vn_path is not None:
                    text = text.replace(str(vn_path), "its VecNormalize statistics")
                raise UsageError(f"RobustnessEvalCallback: {text}") from None
        name = f"{type(self.model).__name__}@{self.num_timesteps}"
        return LoadedAgent(agent, {**agent.meta, "name": name, "path": None, "sha256": None})

    def _save_best(self, where: Path) -> None:
        """The model and, behind VecNormalize, its statistics of this moment: the policy
        acts on the observations those statistics normalise, so the one is of no use
        without the other."""
        vn = self.model.get_vec_normalize_env()
        stats = where / BEST_VECNORMALIZE
        if vn is not None:
            vn.save(str(stats))
        elif stats.exists():  # an earlier run's, which this model never saw: not its pair
            stats.unlink()
        self.model.save(where / BEST_MODEL)

    def evaluate_now(self) -> bool:
        """Evaluate, log and judge the model now; ``False`` when training should stop."""
        loaded = self.agent()
        kw: dict[str, Any] = dict(episodes=self.episodes, seeds=self.seeds, workers=self.workers)
        results: dict[str, Result] = {}
        if self.clean:
            results["clean"] = evaluate(loaded, self.task, None, **kw)
        for atk in self.attacks:
            results[str(atk)] = evaluate(loaded, self.task, atk, **kw)
        self.last_results = results
        p = self.prefix
        for label, r in results.items():
            key = "clean" if label == "clean" else log_key(label)
            # SB3's stdout table cuts keys to 36 characters, and two specs' cut keys
            # collide: per-attack keys go to the other formats, clean and worst to all
            hide = None if label == "clean" else ("stdout", "log")
            self.logger.record(f"{p}/{key}/return", r.mean, exclude=hide)
            self.logger.record(f"{p}/{key}/success", r.success_rate, exclude=hide)
        worst = min(r.mean for label, r in results.items() if label != "clean")
        self.logger.record(f"{p}/worst/return", worst)
        self.logger.dump(self.num_timesteps)
        self.evaluations.append((int(self.num_timesteps), worst))
        if self.verbose:
            clean = f"clean {results['clean'].mean:.2f}, " if "clean" in results else ""
            print(f"robustcheck @ {self.num_timesteps} steps: {clean}worst attacked {worst:.2f}")
        if worst > self.best_return:
            self.best_return = worst
            if self.best_model_save_path is not None:
                self._save_best(self.best_model_save_path)
        if self.stop_at_return is not None and worst >= self.stop_at_return:
            if self.verbose:
                print(f"robustcheck: worst attacked return {worst:.2f} ≥ {self.stop_at_return}")
            return False
        return True
