"""The base algorithms by name, each a frozen :class:`~robustcheck.algos.spec.AlgorithmSpec`.

Names with defences (``+scaa``, ``-simsr+sar``) are built one layer up, by
:func:`robustcheck.defenses.registry.get_algorithm`, since defences wrap algorithms.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from robustcheck.algos.ddpg import DDPG
from robustcheck.algos.gcsl import GCSL
from robustcheck.algos.gofar import GoFAR
from robustcheck.algos.names import BASE_ALGOS, AlgoName
from robustcheck.algos.simsr import with_simsr
from robustcheck.algos.spec import AlgorithmSpec

BASE_SPECS: Mapping[str, AlgorithmSpec] = MappingProxyType(
    {
        "ddpg": AlgorithmSpec("ddpg", DDPG, default_relabel=0.5, trains_critic=True),
        "gcsl": AlgorithmSpec("gcsl", GCSL, default_relabel=1.0, trains_critic=False),
        "gofar": AlgorithmSpec("gofar", GoFAR, default_relabel=0.0, trains_critic=False),
    }
)
"""DDPG+HER (relabel 0.5), GCSL (every goal relabelled) and GoFAR (no relabelling), as
GoFAR's code trains them."""

assert tuple(BASE_SPECS) == BASE_ALGOS, "every base algorithm name has a spec"


def undefended_spec(name: AlgoName, simsr_weight: float = 1.0) -> AlgorithmSpec:
    """The spec of ``name`` without its defences: the base, with SimSR when named."""
    spec = BASE_SPECS[name.base]
    return with_simsr(spec, simsr_weight) if name.simsr else spec
