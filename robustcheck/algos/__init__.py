"""Offline GCRL algorithms sharing one training loop (:mod:`robustcheck.algos.training`).

Names: ``ddpg``, ``gcsl``, ``gofar``; each with SimSR on the encoder (``ddpg-simsr``, …);
defended: ``<base>+scaa`` (SCR adversarial augmentation, the paper's Alg. 1),
``<base>-simsr+sar`` (SimSR with the sensitivity-aware regulariser, Def. 5) and
``<base>-simsr+sar+scaa`` (both: the paper's ARTs). :class:`AlgoName` parses them.

This package's top level is light (names and :class:`TrainConfig`, no torch), so command
parsers can list the algorithms; the networks live in its modules:

* :mod:`~robustcheck.algos.registry` — the base algorithms' specs
  (:class:`~robustcheck.algos.spec.AlgorithmSpec`); names with defences are built by
  :func:`robustcheck.defenses.registry.get_algorithm`;
* :mod:`~robustcheck.algos.training` — :func:`~robustcheck.algos.training.train`;
* :mod:`~robustcheck.algos.callbacks` — what happens after each epoch;
* :mod:`~robustcheck.algos.checkpointer` — save and resume.
"""

from __future__ import annotations

from robustcheck.algos.config import TrainConfig
from robustcheck.algos.names import ALGOS, BASE_ALGOS, DEFENDED, DEFENSES, AlgoName

__all__ = ["ALGOS", "BASE_ALGOS", "DEFENDED", "DEFENSES", "AlgoName", "TrainConfig"]
