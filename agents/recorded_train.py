"""Print a zoo agent's recorded ``robustcheck train`` arguments with some replaced, for the
zoo scripts that retrain an agent's recipe (``make_defended.sh``: the defended algorithm
from scratch; ``make_multiseed_fix.sh``: other training seeds).

    python agents/recorded_train.py FetchReach-v4/ddpg --seed 1 --out agents/x.safetensors
    → --env FetchReach-v4 --algo ddpg --dataset ... --seed 1 --out agents/x.safetensors ...
"""

from __future__ import annotations

import shlex
import sys

from robustcheck.fix.scratch import recorded_train as _recorded
from robustcheck.zoo import Zoo


def recorded_train(name: str, overrides: list[str]) -> list[str]:
    """The arguments after ``robustcheck train`` in ``name``'s manifest entry, each
    ``--flag value`` pair of ``overrides`` replacing the recorded value (or added)."""
    words = _recorded(Zoo.discover().entries()[name]["train_command"], overrides)
    if words is None:
        raise SystemExit(f"{name} records no robustcheck train command")
    return words


if __name__ == "__main__":
    print(shlex.join(recorded_train(sys.argv[1], sys.argv[2:])))
