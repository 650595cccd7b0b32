"""Algorithm names: ``<base>[-simsr][+sar][+sareg][+scaa]``, parsed into :class:`AlgoName`.

Pure data (no torch): the CLI's parsers and ``--help`` read these names without loading
any network code. Which class and which wrappers a name builds is the registry's job
(:mod:`robustcheck.algos.registry` for the base algorithms,
:mod:`robustcheck.defenses.registry` for the defended ones).
"""

from __future__ import annotations

from dataclasses import dataclass

from robustcheck.errors import UsageError

BASE_ALGOS = ("ddpg", "gcsl", "gofar")
"""The offline algorithms robustcheck trains (GoFAR's three baselines)."""

DEFENSE_ORDER = ("sar", "sareg", "scaa")
"""Defence suffixes in the order a name spells them (SAR is part of the SimSR loss the
agent is trained with; SAReg adds a term to the actor's loss; SCAA wraps whatever
algorithm results)."""

DEFENSES = (
    "scaa",
    "sar",
    "scaa+sar",
    "sareg",
    "sareg+scaa",
    "sar+sareg",
    "sar+sareg+scaa",
)
"""What ``robustcheck fix`` can compose onto an agent's algorithm: SCAA (Alg. 1), SAR on
the SimSR loss (Def. 5), both (the paper's ARTs on a SimSR agent; spelled ``scaa+sar``),
and the state-adversarial smoothness regulariser ``sareg`` (SA-DDPG's, Zhang et al.
2020) alone or with them."""


@dataclass(frozen=True)
class AlgoName:
    """A parsed algorithm name: the base algorithm, whether it trains with a SimSR loss on
    its encoder, and the defences composed onto it.

    Example:
        >>> AlgoName.parse("gofar-simsr+sar+scaa")
        AlgoName(base='gofar', simsr=True, defenses=('sar', 'scaa'))
        >>> str(AlgoName("ddpg", defenses=("scaa",)))
        'ddpg+scaa'
    """

    base: str
    """One of :data:`BASE_ALGOS`."""
    simsr: bool = False
    """Whether the encoder is also trained with the SimSR loss (``-simsr``)."""
    defenses: tuple[str, ...] = ()
    """Defences in :data:`DEFENSE_ORDER`: ``sar`` (needs ``simsr``: it replaces SimSR's
    reward difference), ``sareg`` (the smoothness regulariser on the actor), ``scaa``."""

    def __post_init__(self) -> None:
        valid = (
            self.base in BASE_ALGOS
            and self.defenses == tuple(d for d in DEFENSE_ORDER if d in self.defenses)
            and len(set(self.defenses)) == len(self.defenses)
            and (self.simsr or "sar" not in self.defenses)
        )
        if not valid:
            raise unknown_algorithm(self._spelled())

    def _spelled(self) -> str:
        return (
            self.base + ("-simsr" if self.simsr else "") + "".join(f"+{d}" for d in self.defenses)
        )

    def __str__(self) -> str:
        return self._spelled()

    @classmethod
    def parse(cls, name: str | AlgoName) -> AlgoName:
        """``"ddpg-simsr+sar"`` → ``AlgoName("ddpg", True, ("sar",))``; a
        :class:`UsageError` listing every valid name for anything else."""
        if isinstance(name, AlgoName):
            return name
        head, *defenses = str(name).split("+")
        base = head.removesuffix("-simsr")
        try:
            return cls(base, base != head, tuple(defenses))
        except UsageError:
            raise unknown_algorithm(name) from None

    @property
    def undefended(self) -> AlgoName:
        """The same algorithm without defences (``gofar-simsr+sar`` → ``gofar-simsr``)."""
        return AlgoName(self.base, self.simsr)

    def defended(self, defense: str) -> AlgoName:
        """The algorithm ``robustcheck fix`` fine-tunes an agent trained by ``self`` with:
        ``defense`` (one of :data:`DEFENSES`) replaces any defences it had; SAR makes it a
        SimSR algorithm (SAR is a term of the SimSR loss), SCAA keeps its SimSR loss.

        Example:
            >>> str(AlgoName.parse("ddpg-simsr").defended("scaa+sar"))
            'ddpg-simsr+sar+scaa'
            >>> str(AlgoName.parse("gcsl+scaa").defended("sareg"))
            'gcsl+sareg'
        """
        if defense not in DEFENSES:
            raise UsageError(f"unknown defence {defense!r}: choose auto, {', '.join(DEFENSES)}")
        parts = set(defense.split("+"))
        return AlgoName(
            self.base,
            self.simsr or "sar" in parts,
            tuple(d for d in DEFENSE_ORDER if d in parts),
        )


def unknown_algorithm(name: object) -> UsageError:
    """The error for a name that is not one of :data:`ALGOS` + :data:`DEFENDED`."""
    return UsageError(f"unknown algorithm {name!r}: choose one of {', '.join(ALGOS + DEFENDED)}")


ALGOS = (*BASE_ALGOS, *(f"{a}-simsr" for a in BASE_ALGOS))
"""Every undefended algorithm name."""

DEFENDED = (
    *(f"{a}+scaa" for a in BASE_ALGOS),
    *(f"{a}-simsr+sar" for a in BASE_ALGOS),
    *(f"{a}-simsr+scaa" for a in BASE_ALGOS),
    *(f"{a}-simsr+sar+scaa" for a in BASE_ALGOS),
    *(f"{a}{s}+sareg{d}" for s in ("", "-simsr") for d in ("", "+scaa") for a in BASE_ALGOS),
    *(f"{a}-simsr+sar+sareg{d}" for d in ("", "+scaa") for a in BASE_ALGOS),
)
"""Every defended algorithm name (what ``robustcheck fix`` names its agents; each can
also be trained from scratch)."""
