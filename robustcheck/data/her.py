"""Hindsight relabelling sampler (HER "future" strategy, as in GoFAR's offline code).

A transition ``(s_t, a_t, s_{t+1})`` is drawn uniformly from the dataset; with
probability ``relabel`` its goal is replaced by an achieved goal ``ag_{t'}`` with
``t' ~ U{t+1, …, T}`` (``T``: that episode's length; episodes may differ in length). The
reward is the sparse reward of the *next* achieved goal in {−1, 0}: ``success(ag_{t+1},
g) − 1`` with the env's success test (:attr:`Transitions.success`), on the Fetch tasks
``−1[||ag_{t+1} − g|| > 0.05]``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from robustcheck.data.dataset import Transitions
from robustcheck.envs import SUCCESS_THRESHOLD


class Batch(NamedTuple):
    """A minibatch of (relabelled) transitions, float32 tensors."""

    s: torch.Tensor  # (B, obs_dim)
    a: torch.Tensor  # (B, action_dim)
    s2: torch.Tensor  # (B, obs_dim)
    g: torch.Tensor  # (B, goal_dim)
    r: torch.Tensor  # (B, 1) sparse reward in {-1, 0}
    s0: torch.Tensor  # (B, obs_dim) first observation of the episode (GoFAR's V(s0) term)
    ag: torch.Tensor  # (B, goal_dim) achieved goal at t
    ag2: torch.Tensor  # (B, goal_dim) achieved goal at t + 1
    relabelled: torch.Tensor  # (B,) bool
    offset: torch.Tensor  # (B,) t' − t for relabelled goals (0 where not relabelled)

    def to(self, device: torch.device) -> Batch:
        """The same batch on ``device`` (on the CPU: the same tensors, nothing copied)."""
        return Batch(*(x.to(device) for x in self))


class HERSampler:
    """Draws :class:`Batch` es from :class:`Transitions` with its own numpy Generator, on
    ``device`` (where the networks they train live).

    Example:
        >>> import numpy as np
        >>> N, T = 4, 50
        >>> data = Transitions(np.zeros((N, T + 1, 10)), np.zeros((N, T + 1, 3)),
        ...                    np.ones((N, T, 3)), np.zeros((N, T, 4), np.float32))
        >>> batch = HERSampler(data, relabel=1.0, seed=0).sample(8)
        >>> bool(batch.relabelled.all()), float(batch.r.sum())  # relabelled onto ag: reached
        (True, 0.0)
    """

    def __init__(
        self, data: Transitions, relabel: float, seed: int = 0, device: str | torch.device = "cpu"
    ):
        self.data = data
        self.relabel = float(relabel)
        self.rng = np.random.default_rng(seed)
        self.device = torch.device(device)

    def sample(self, batch_size: int) -> Batch:
        d = self.data
        N, T = d.n_episodes, d.horizon
        rng = self.rng
        ep = rng.integers(0, N, batch_size)
        if d.lengths is None:
            length: int | np.ndarray = T
            t = rng.integers(0, T, batch_size)
        else:
            length = d.lengths[ep]
            t = rng.integers(0, length)
        relabel = rng.uniform(size=batch_size) < self.relabel
        future = t + 1 + (rng.uniform(size=batch_size) * (length - t)).astype(np.int64)
        g = d.g[ep, t].copy()
        g[relabel] = d.ag[ep[relabel], future[relabel]]
        ag2 = d.ag[ep, t + 1]
        if d.success is None:
            r = -(np.linalg.norm(ag2 - g, axis=-1) > SUCCESS_THRESHOLD).astype(np.float32)
        else:
            r = (np.asarray(d.success(ag2, g), dtype=np.float32) - 1.0).astype(np.float32)
        f = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float32))  # noqa: E731
        # drawn with numpy on the CPU whatever the device: the same minibatches everywhere
        batch = Batch(
            s=f(d.obs[ep, t]),
            a=f(d.actions[ep, t]),
            s2=f(d.obs[ep, t + 1]),
            g=f(g),
            r=f(r[:, None]),
            s0=f(d.obs[ep, 0]),
            ag=f(d.ag[ep, t]),
            ag2=f(ag2),
            relabelled=torch.as_tensor(relabel),
            offset=torch.as_tensor(np.where(relabel, future - t, 0)),
        )
        return batch.to(self.device)

    def state(self) -> dict:
        """The Generator state (JSON-serialisable), for resuming."""
        st = self.rng.bit_generator.state
        return {
            "bit_generator": st["bit_generator"],
            "state": {k: str(v) for k, v in st["state"].items()},
            "has_uint32": st["has_uint32"],
            "uinteger": st["uinteger"],
        }

    def set_state(self, st: dict) -> None:
        """Restore a state from :meth:`state`."""
        self.rng.bit_generator.state = {
            "bit_generator": st["bit_generator"],
            "state": {k: int(v) for k, v in st["state"].items()},
            "has_uint32": st["has_uint32"],
            "uinteger": st["uinteger"],
        }
