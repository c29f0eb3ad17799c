"""Each figure's sweep: what it varies (the x-values and, for Figs. 8 and 9, the series), which schemes it
compares, the ``--set`` overrides of each of its points, and the metrics it plots.

The paper gives K in 10..30 at M = 5 (Fig. 5) and M in 2..6 at K = 30 (Fig. 6), and the trajectories at
K = 20, M = 5 (Fig. 10); it gives no x-values for Figs. 7-9, so these sweep a range around the defaults of
docs/model.md (omega = 0.01 from 0.001 to 0.1; epsilon_z = 20 cycles/bit from 0 to 100, under c_z intervals
[500, 1000], [500, 1500] (the default) and [500, 2000]; the relative CSI error bound 0.05 from 0 to 0.2,
under task sizes [2.5, 3.5], [3.5, 4.5] (the default) and [4.5, 5.5] Mbit). Everything a point does not set
is the default of python -m rl.train (docs/model.md), or what the user's own --set and --config make it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from rl.experiments.schemes import SCHEMES, Scheme, scheme
from uavflight.fleet.config import FlightMode

#: The --set paths the figures sweep (rl.train's, from the top; docs/model.md names them).
NUM_UES = "env.params.scenario.num_ues"
NUM_UAVS = "env.params.scenario.num_uavs"
OMEGA = "env.params.reward.energy_weight"
COMPLEXITY_ERROR = "env.params.tasks.complexity_error_cpb"
COMPLEXITY_MIN, COMPLEXITY_MAX = "env.params.tasks.complexity_min_cpb", "env.params.tasks.complexity_max_cpb"
CSI_ERROR = "env.params.channel.csi_error_rel"
SIZE_MIN, SIZE_MAX = "env.params.tasks.size_min_bits", "env.params.tasks.size_max_bits"


class FigureName(Enum):
    CONVERGENCE = "convergence"  # Figs. 3-4
    UES = "ues"  # Fig. 5
    UAVS = "uavs"  # Fig. 6
    OMEGA = "omega"  # Fig. 7
    COMPLEXITY = "complexity"  # Fig. 8
    CSI = "csi"  # Fig. 9
    TRAJECTORIES = "trajectories"  # Fig. 10
    FLIGHT = "flight"  # ours: the two flight modes side by side


Override = tuple[str, str]  # (--set path, value), as rl.train takes it


@dataclass(frozen=True)
class Series:
    """One line family of a figure (Figs. 8, 9: an interval of c_z or of the task size); label "" for none."""

    label: str
    overrides: tuple[Override, ...] = ()


NO_SERIES = (Series(""),)


@dataclass(frozen=True)
class Point:
    """One point of a sweep: the x-value, the series, and every --set that makes it (the figure's fixed
    settings, the series', then the x-value's)."""

    x_value: str
    series: str
    overrides: tuple[Override, ...]


@dataclass(frozen=True)
class FigureSpec:
    """A figure: x_name is the CSV's name for what it varies (x_path the --set path it goes to; None for the
    convergence curves, whose x is the training episode, and for the flight figure, whose x is the evaluation
    flight mode); fixed: the --set overrides of every point; metrics: what it plots, the first the main one."""

    name: FigureName
    paper: str
    title: str
    x_name: str
    x_label: str
    x_values: tuple[str, ...]
    x_path: str | None
    fixed: tuple[Override, ...]
    schemes: tuple[Scheme, ...]
    metrics: tuple[str, ...]
    series: tuple[Series, ...] = NO_SERIES
    log_x: bool = False

    @property
    def trains_only(self) -> bool:
        """The convergence figure reads the training curves; it evaluates nothing."""
        return self.name is FigureName.CONVERGENCE

    @property
    def swept_paths(self) -> tuple[str, ...]:
        """The --set paths the figure sets itself (a user's --set may not touch them)."""
        paths = [p for p, _ in self.fixed] + [p for s in self.series for p, _ in s.overrides]
        return tuple(dict.fromkeys([*paths, *([self.x_path] if self.x_path else [])]))

    def points(self) -> list[Point]:
        """Every point, series by series; a figure whose x is not a --set path (the convergence curves, the
        flight figure) has one per series, with x_value "" (the plan gives it its x)."""
        out = []
        for series in self.series:
            if self.x_path is None:
                out.append(Point("", series.label, (*self.fixed, *series.overrides)))
                continue
            for x in self.x_values:
                out.append(Point(x, series.label, (*self.fixed, *series.overrides, (self.x_path, x))))
        return out


def _schemes(*keys: str) -> tuple[Scheme, ...]:
    return tuple(scheme(k) for k in keys)


LEARNERS = tuple(s for s in SCHEMES if s.learner)
#: Where the flight figure trains its policies (each evaluated in both).
FLIGHT_TRAIN_MODES = (FlightMode.IDEAL, FlightMode.RUCKIG)

FIGURES: dict[FigureName, FigureSpec] = {
    spec.name: spec
    for spec in (
        FigureSpec(
            FigureName.CONVERGENCE,
            "Figs. 3-4",
            "Convergence: UE and UAV reward per training episode",
            "episode",
            "training episode",
            (),
            None,
            ((NUM_UES, "20"), (NUM_UAVS, "5")),
            LEARNERS,
            ("ue_reward", "uav_reward"),
        ),
        FigureSpec(
            FigureName.UES,
            "Fig. 5",
            "E_total against the number of UEs K (M = 5)",
            "num_ues",
            "number of UEs K",
            ("10", "15", "20", "25", "30"),
            NUM_UES,
            ((NUM_UAVS, "5"),),
            SCHEMES,
            ("weighted_energy_j",),
        ),
        FigureSpec(
            FigureName.UAVS,
            "Fig. 6",
            "E_total against the number of UAVs M (K = 30)",
            "num_uavs",
            "number of UAVs M",
            ("2", "3", "4", "5", "6"),
            NUM_UAVS,
            ((NUM_UES, "30"),),
            SCHEMES,
            ("weighted_energy_j",),
        ),
        FigureSpec(
            FigureName.OMEGA,
            "Fig. 7",
            "UE and UAV energy against the weight omega",
            "energy_weight",
            "weight omega of the UAV energy",
            ("0.001", "0.003", "0.01", "0.03", "0.1"),
            OMEGA,
            ((NUM_UES, "20"), (NUM_UAVS, "5")),
            _schemes("bmappo", "greedy", "heuristic"),
            ("ue_energy_j", "uav_energy_j"),
            log_x=True,
        ),
        FigureSpec(
            FigureName.COMPLEXITY,
            "Fig. 8",
            "E_total against the complexity error bound epsilon_z, per interval of c_z",
            "complexity_error_cpb",
            "complexity error bound epsilon_z (cycles/bit)",
            ("0", "25", "50", "75", "100"),
            COMPLEXITY_ERROR,
            ((NUM_UES, "20"), (NUM_UAVS, "5")),
            _schemes("bmappo", "heuristic"),
            ("weighted_energy_j",),
            series=tuple(
                Series(f"c_z in [{lo}, {hi}]", ((COMPLEXITY_MIN, lo), (COMPLEXITY_MAX, hi)))
                for lo, hi in (("500", "1000"), ("500", "1500"), ("500", "2000"))
            ),
        ),
        FigureSpec(
            FigureName.CSI,
            "Fig. 9",
            "E_total against the CSI error bound epsilon_k,m (relative), per interval of the task size",
            "csi_error_rel",
            "CSI error bound epsilon_k,m (relative to ||h_hat||)",
            ("0", "0.05", "0.1", "0.15", "0.2"),
            CSI_ERROR,
            ((NUM_UES, "20"), (NUM_UAVS, "5")),
            _schemes("bmappo", "heuristic"),
            ("weighted_energy_j",),
            series=tuple(
                Series(f"d_k in [{lo}, {hi}] Mbit", ((SIZE_MIN, f"{lo}e6"), (SIZE_MAX, f"{hi}e6")))
                for lo, hi in (("2.5", "3.5"), ("3.5", "4.5"), ("4.5", "5.5"))
            ),
        ),
        FigureSpec(
            FigureName.TRAJECTORIES,
            "Fig. 10",
            "The trained UAVs' flown paths over the UE map (K = 20, M = 5)",
            "num_ues",
            "number of UEs K",
            ("20",),
            NUM_UES,
            ((NUM_UAVS, "5"),),
            _schemes("bmappo"),
            ("weighted_energy_j",),
        ),
        FigureSpec(
            FigureName.FLIGHT,
            "ours",
            "The same policies flown ideal and through the flight chain (ruckig)",
            "eval_flight",
            "flight mode of the evaluation",
            tuple(m.value for m in FlightMode),
            None,
            ((NUM_UES, "20"), (NUM_UAVS, "5")),
            _schemes("bmappo", "greedy", "heuristic"),
            (
                "weighted_energy_j",
                "ue_reward",
                "deadline_met_wc",
                "energy_uav_fly_j",
                "tracking_error_max_m",
                "csi_error_exceeded",
            ),
        ),
    )
}
