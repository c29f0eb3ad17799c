"""The budgets of ``--preset test|quick|paper``: episodes per training run, their length, worlds per
evaluation and seeds, per figure where one figure needs fewer to fit.

``test`` keeps every figure's x-values and schemes with tiny budgets (seconds: the tests use it).
``quick`` is sized with rl.experiments.costs so that each figure finishes in at most 20 minutes on 2 cores
with ``--workers 2``: fewer training episodes and seeds than the paper, said in every output. ``paper``
is the paper's budget (Sec. V: 300 episodes of 200 slots) with 5 seeds.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum

from rl.experiments.figures import FigureName
from uavflight.checks import require_int_at_least


class PresetName(Enum):
    TEST = "test"
    QUICK = "quick"
    PAPER = "paper"


@dataclass(frozen=True)
class Budget:
    """episodes of slots each per training run, n_envs worlds at a time; eval_worlds per evaluation; seeds
    per point (training seeds 0..seeds-1); smooth: the convergence plot's trailing mean, in episodes."""

    episodes: int
    slots: int
    n_envs: int
    eval_worlds: int
    seeds: int
    smooth: int = 1

    def __post_init__(self) -> None:
        for name in ("episodes", "slots", "n_envs", "eval_worlds", "seeds", "smooth"):
            require_int_at_least(self, name, 1)
        if self.episodes % self.n_envs:
            raise ValueError(f"Budget.episodes = {self.episodes} is not a multiple of n_envs = {self.n_envs}")

    def describe(self) -> str:
        return (
            f"{self.episodes} training episodes of {self.slots} slots, {self.seeds} seed{'s' * (self.seeds > 1)}, "
            f"{self.eval_worlds} evaluation worlds"
        )


@dataclass(frozen=True)
class Preset:
    name: PresetName
    budget: Budget
    per_figure: tuple[tuple[FigureName, Budget], ...] = ()
    note: str = ""

    def note_for(self, budget: Budget) -> str:
        """What the budget is against the paper's, for the outputs; the test preset's own note."""
        if self.name is PresetName.TEST:
            return self.note
        short = []
        if budget.episodes < PAPER_EPISODES:
            short.append(f"fewer training episodes than the paper's {PAPER_EPISODES}")
        if budget.seeds < PAPER_SEEDS:
            short.append(f"fewer seeds than the paper preset's {PAPER_SEEDS}")
        if not short:
            return f"the paper's budget: {PAPER_EPISODES} episodes of {PAPER_SLOTS} slots (Sec. V)"
        return " and ".join(short) + ": trends, not the paper's converged numbers"

    def for_figure(self, figure: FigureName, seeds: int | None = None) -> Budget:
        """The figure's budget, with seeds replaced when given (--seeds)."""
        budget = dict(self.per_figure).get(figure, self.budget)
        return budget if seeds is None else replace(budget, seeds=seeds)


PAPER_EPISODES, PAPER_SLOTS = 300, 200  # paper Sec. V
PAPER_SEEDS = 5  # the paper states none; 5 gives a t-interval of useful width (t = 2.78)

#: Sized with rl.experiments.costs for at most about 14 minutes a figure with --workers 2 (--dry-run gives each
#: figure's estimate), which leaves room for a machine whose two cores also run other work. Measured: ues took
#: 11.9 min at these 32 episodes (estimated 11 min; load average 2-3 from other work), and 31 min at 60
#: episodes with a load average of 4-5. The sweeps over K and M train 20 runs per seed, and Greedy's
#: evaluations (a search per slot) are a sixth of their time, hence two evaluation worlds per seed.
QUICK_BUDGET = Budget(episodes=32, slots=PAPER_SLOTS, n_envs=4, eval_worlds=2, seeds=2, smooth=5)

PRESETS: dict[PresetName, Preset] = {
    PresetName.TEST: Preset(
        PresetName.TEST,
        Budget(episodes=4, slots=8, n_envs=2, eval_worlds=2, seeds=2),
        note="for the tests: tiny budgets, numbers that mean nothing",
    ),
    PresetName.QUICK: Preset(
        PresetName.QUICK,
        QUICK_BUDGET,
        per_figure=(
            (FigureName.CONVERGENCE, replace(QUICK_BUDGET, episodes=160, seeds=3)),
            (FigureName.OMEGA, replace(QUICK_BUDGET, episodes=120)),
            (FigureName.COMPLEXITY, replace(QUICK_BUDGET, episodes=60)),
            (FigureName.CSI, replace(QUICK_BUDGET, episodes=60)),
            (FigureName.TRAJECTORIES, replace(QUICK_BUDGET, episodes=PAPER_EPISODES, eval_worlds=4)),
            (FigureName.FLIGHT, replace(QUICK_BUDGET, episodes=160)),
        ),
    ),
    PresetName.PAPER: Preset(
        PresetName.PAPER,
        Budget(episodes=PAPER_EPISODES, slots=PAPER_SLOTS, n_envs=4, eval_worlds=10, seeds=PAPER_SEEDS, smooth=10),
    ),
}
