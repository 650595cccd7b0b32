"""Seed derivation: every random stream in robustcheck is a pure function of user seeds.

An evaluation seed ``k`` expands to episode reset seeds, and each episode owns its own
noise stream; nothing depends on how many episodes run at once or on thread counts.
"""

from __future__ import annotations

import numpy as np

# Stream tags keep the streams of one seed apart (reset seeds vs. attack noise vs. data).
RESET, NOISE, DATA, TRAIN, EXPERT = 0, 1, 2, 3, 4


def derive(*key: int) -> int:
    """A 31-bit seed from an integer key (``SeedSequence`` mixing: no collisions in practice)."""
    return int(np.random.SeedSequence([int(k) for k in key]).generate_state(1)[0] >> 1)


def episode_seeds(seed: int, episodes: int) -> np.ndarray:
    """Reset seeds of the ``episodes`` evaluation episodes of evaluation seed ``seed``."""
    return np.array([derive(RESET, seed, j) for j in range(episodes)], dtype=np.int64)


def uniform_table(seeds: np.ndarray, stream: int, shape: tuple[int, ...]) -> np.ndarray:
    """``U(−1, 1)`` noise of ``shape`` for each episode, drawn from that episode's own stream."""
    return np.stack(
        [np.random.default_rng(derive(stream, int(s))).uniform(-1, 1, shape) for s in seeds]
    ).astype(np.float32)
