"""Why ``fix`` fine-tunes an agent another tool trained with GCSL, not DDPG: both, warm
started from the SB3 SAC agent, on 20 of its own noisy rollouts (the data ``fix
--rollouts 20`` collects), then its clean return (seed 0, 10 episodes).

    python agents/sb3/probe_finetune.py   # ~1 min on 2 cores; prints one line per run

DDPG's critics are refitted first (2000 warm-up updates, the actor frozen) and it steps at
lr 1e-4; GCSL at its default lr. Measured (2026-12-16, 2 cores): the input 29.72; DDPG
after 10 updates 2.23; GCSL after 100 updates 29.43.
"""

from __future__ import annotations

from pathlib import Path

import torch

from robustcheck import agents
from robustcheck.algos.callbacks import TrainCallback
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.training import WarmStart, train
from robustcheck.data.dataset import load_dataset
from robustcheck.defenses.registry import get_algorithm
from robustcheck.evaluation import evaluate
from robustcheck.fix.data import fine_tuning_data

ENV = "FetchReach-v4"
ZIP = Path(__file__).with_name("FetchReach-v4-sac-her.zip")


class NoEval(TrainCallback):
    """No per-epoch evaluation: the one after training is the number."""


def main() -> None:
    torch.set_num_threads(1)
    parent = agents.load(ZIP, ENV)
    data = load_dataset(fine_tuning_data(parent, ENV, rollouts=20, seed=0).path, ENV)
    print(f"input: clean {evaluate(parent, ENV, episodes=10, seeds=[0]).mean:.2f}")
    for algo, updates, lr, warmup in (("ddpg", 10, 1e-4, 2000), ("gcsl", 100, None, 0)):
        cfg = TrainConfig(epochs=1, cycles=updates // 10, batches=10, batch_size=256, seed=0,
                          lr_actor=lr, lr_critic=lr)  # fmt: skip
        out = train(get_algorithm(algo), data, ENV, cfg, callbacks=[NoEval()],
                    warm_start=WarmStart(parent.agent, warmup_updates=warmup))  # fmt: skip
        clean = evaluate(out.agent, ENV, episodes=10, seeds=[0]).mean
        print(f"{algo}: {updates} updates (lr {lr or 'default'}): clean {clean:.2f}")


if __name__ == "__main__":
    main()
