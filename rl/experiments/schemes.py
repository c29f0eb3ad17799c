"""The schemes a figure compares: the four learners (a ``python -m rl.train --algo``) and the non-learning
controllers (a ``--policy`` of ``python -m rl.evaluate``), in the order the figures list them.

A learner's point is a training run of its own, evaluated afterwards; a non-learning scheme's point is an
evaluation only. Which of them this version of the project has is read from rl.config.Algo and
rl.baselines.Baseline, so a scheme that another change adds appears here by its name alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class SchemeKind(Enum):
    LEARNER = "learner"  # trained with python -m rl.train --algo NAME, then evaluated
    BASELINE = "baseline"  # evaluated only, as python -m rl.evaluate --policy NAME


@dataclass(frozen=True)
class Scheme:
    """key: the name in the command line and the CSV files (the --algo or --policy value); label: the paper's."""

    key: str
    label: str
    kind: SchemeKind

    @property
    def learner(self) -> bool:
        return self.kind is SchemeKind.LEARNER


SCHEMES: tuple[Scheme, ...] = (
    Scheme("bmappo", "b-MAPPO", SchemeKind.LEARNER),
    Scheme("mappo", "Pure-MAPPO", SchemeKind.LEARNER),
    Scheme("maddpg", "MADDPG", SchemeKind.LEARNER),
    Scheme("bmappo-cvx", "DRL+CVX", SchemeKind.LEARNER),
    Scheme("greedy", "Greedy", SchemeKind.BASELINE),
    Scheme("random", "uniform random", SchemeKind.BASELINE),
    Scheme("heuristic", "heuristic", SchemeKind.BASELINE),
)
BY_KEY = {s.key: s for s in SCHEMES}


def scheme(key: str) -> Scheme:
    """The scheme named key (ValueError naming it and the known ones)."""
    try:
        return BY_KEY[key]
    except KeyError:
        raise ValueError(f"scheme {key!r}: not one of {', '.join(BY_KEY)}") from None


def available(s: Scheme) -> bool:
    """Whether this version of rl.train (learners) or rl.evaluate (the others) has the scheme."""
    from rl.baselines import Baseline
    from rl.config import Algo

    values = {a.value for a in Algo} if s.learner else {b.value for b in Baseline}
    return s.key in values


def require_available(schemes: tuple[Scheme, ...]) -> None:
    """ValueError naming every scheme this version cannot run, and how to leave them out."""
    missing = [s for s in schemes if not available(s)]
    if missing:
        what = ", ".join(
            f"{s.key} (python -m rl.{'train --algo' if s.learner else 'evaluate --policy'} {s.key})" for s in missing
        )
        raise ValueError(f"this version has no {what}; leave it out with --schemes")
