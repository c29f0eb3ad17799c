"""The scenario and system parameters of the paper (Table I) and of docs/model.md's fill-ins, in one place.

Each value has one default here. Values the paper gives cite "Table I"; values it leaves out cite their
source (see docs/model.md, "Values the paper does not give"). The flight-side limits (region,
altitude, v_max, a_max, j_max, d_min) and the propulsion model live in ``uavflight`` and are composed in,
so that the flight layer needs nothing from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from uavflight.checks import (
    require_enum,
    require_in_range,
    require_int_at_least,
    require_nonnegative,
    require_positive,
)
from uavflight.energy import RotorcraftPowerParams
from uavflight.guidance.limits import KinematicLimits

SPEED_OF_LIGHT_MPS = 299_792_458.0


class Beamformer(Enum):
    """Receive beamformer at each UAV, computed on the estimated CSI."""

    MMSE = "mmse"
    MRC = "mrc"


class PenaltyShape(Enum):
    """How P(r, p, q) = 2 - exp(-[(r - p) / q]^+) reads the paper's bracket.

    HINGE: [x]^+ = max(x, 0), a penalty that grows smoothly from 1 with the violation (the default: the
    paper's text calls it a penalty for the amount of violation). CEILING: the literal ceil(x)^+, which
    makes any violation cost at least 2 - e^-1 = 1.63, kept to reproduce the paper as typeset.
    """

    HINGE = "hinge"
    CEILING = "ceiling"


class CollisionCombine(Enum):
    """How the per-neighbour collision penalties of a UAV combine (docs/model.md: the paper's sum is M - 1 when safe).

    PRODUCT (the default): each close neighbour multiplies the reward, so two near misses cost more than
    one; a safe UAV's factor is 1. MEAN: the average over the M - 1 neighbours, also 1 when safe.
    """

    PRODUCT = "product"
    MEAN = "mean"


@dataclass(frozen=True)
class ScenarioParams:
    """Sizes and timing: K UEs, M UAVs, N slots of length delta."""

    num_ues: int = 20  # K, Table I (Fig. 6 uses 30)
    num_uavs: int = 5  # M, Table I
    slot_s: float = 1.0  # delta, Table I
    num_slots: int = 200  # N, paper Sec. V (episode length 200 steps)

    def __post_init__(self) -> None:
        require_int_at_least(self, "num_ues", 1)
        require_int_at_least(self, "num_uavs", 1)
        require_int_at_least(self, "num_slots", 1)
        require_positive(self, ("slot_s",))


@dataclass(frozen=True)
class TaskParams:
    """Multi-type tasks with uncertain complexity."""

    num_types: int = 5  # Z, Table I
    # Estimated complexity c_hat_z, evenly spaced over [min, max] (paper Sec. V: c_z in [500, 1500]).
    complexity_min_cpb: float = 500.0
    complexity_max_cpb: float = 1500.0
    complexity_error_cpb: float = 20.0  # epsilon_z, Table I (bound on |c_z - c_hat_z|)
    size_min_bits: float = 3.5e6  # D_min, paper Sec. V (3.5 Mbit, 1 Mbit = 1e6 bit)
    size_max_bits: float = 4.5e6  # D_max
    # t_k^max; None means the slot length (docs/model.md: the deadline is the slot).
    deadline_s: float | None = None

    def __post_init__(self) -> None:
        require_int_at_least(self, "num_types", 1)
        require_positive(self, ("complexity_min_cpb", "complexity_max_cpb", "size_min_bits", "size_max_bits"))
        require_nonnegative(self, ("complexity_error_cpb",))
        if self.complexity_max_cpb < self.complexity_min_cpb:
            raise ValueError(
                f"TaskParams.complexity_max_cpb = {self.complexity_max_cpb!r}: must be >= complexity_min_cpb "
                f"= {self.complexity_min_cpb!r}"
            )
        if self.size_max_bits < self.size_min_bits:
            raise ValueError(
                f"TaskParams.size_max_bits = {self.size_max_bits!r}: must be >= size_min_bits = {self.size_min_bits!r}"
            )
        if self.complexity_error_cpb >= self.complexity_min_cpb:
            raise ValueError(
                f"TaskParams.complexity_error_cpb = {self.complexity_error_cpb!r}: must be below "
                f"complexity_min_cpb = {self.complexity_min_cpb!r} (a task cannot need <= 0 cycles per bit)"
            )
        if self.deadline_s is not None:
            require_positive(self, ("deadline_s",))

    @property
    def complexity_hat_cpb(self) -> np.ndarray:
        """c_hat_z for z = 1..Z: (Z,) cycles per bit."""
        return np.linspace(self.complexity_min_cpb, self.complexity_max_cpb, self.num_types)


@dataclass(frozen=True)
class ChannelParams:
    """Uplink: Rician UPA channel, imperfect CSI, one shared band."""

    bandwidth_hz: float = 10e6  # B, Table I
    noise_power_dbm: float = -85.0  # sigma^2, Table I
    ue_tx_power_w: float = 0.5  # p_k,max, Table I (UEs that offload transmit at it)
    rician_factor: float = 10.0  # varsigma, Table I
    antennas_x: int = 2  # A = 4 antennas as a 2 x 2 UPA (Table I gives A = 4)
    antennas_y: int = 2
    path_gain_ref_db: float = -30.0  # beta_0 at 1 m, docs/model.md fill-in (common UAV value, e.g. Zeng 2019)
    path_loss_exponent: float = 2.2  # beta, docs/model.md fill-in
    carrier_freq_hz: float = 2e9  # f_c, docs/model.md fill-in
    antenna_spacing_wavelengths: float = 0.5  # b / lambda, docs/model.md fill-in (half a wavelength)
    # epsilon_k,m, Table I, read as relative: ||dh|| <= 0.05 ||h_hat|| (docs/model.md errata).
    csi_error_rel: float = 0.05
    beamformer: Beamformer = Beamformer.MMSE

    def __post_init__(self) -> None:
        require_positive(
            self,
            ("bandwidth_hz", "ue_tx_power_w", "carrier_freq_hz", "antenna_spacing_wavelengths", "path_loss_exponent"),
        )
        require_nonnegative(self, ("rician_factor",))
        require_in_range(self, "noise_power_dbm", -250.0, 100.0)
        require_in_range(self, "path_gain_ref_db", -250.0, 100.0)
        require_int_at_least(self, "antennas_x", 1)
        require_int_at_least(self, "antennas_y", 1)
        require_in_range(self, "csi_error_rel", 0.0, 1.0, high_open=True)
        require_enum(self, "beamformer", Beamformer)

    @property
    def num_antennas(self) -> int:
        return self.antennas_x * self.antennas_y

    @property
    def noise_power_w(self) -> float:
        return 10.0 ** (self.noise_power_dbm / 10.0) * 1e-3

    @property
    def path_gain_ref(self) -> float:
        return 10.0 ** (self.path_gain_ref_db / 10.0)

    @property
    def wavelength_m(self) -> float:
        return SPEED_OF_LIGHT_MPS / self.carrier_freq_hz


@dataclass(frozen=True)
class ComputeParams:
    """CPUs of the UEs and the UAVs."""

    ue_cpu_max_hz: float = 1e9  # f_k,max, Table I
    uav_cpu_max_hz: float = 10e9  # f_u,max per UAV, Table I (its f_d,max)
    # kappa, docs/model.md fill-in: the effective switched capacitance common in MEC papers.
    switched_capacitance: float = 1e-28

    def __post_init__(self) -> None:
        require_positive(self, ("ue_cpu_max_hz", "uav_cpu_max_hz", "switched_capacitance"))


@dataclass(frozen=True)
class RewardParams:
    """Weights and thresholds of the objective and the agents' rewards."""

    # omega (and varpi), docs/model.md fill-in: puts omega * E_fly on the scale of a UE's energy, so that a
    # UE's per-step reward lands near the paper's reported -3.
    energy_weight: float = 0.01  # omega, in E_total and the UE reward
    uav_energy_weight: float = 0.01  # varpi, in the UAV reward
    centroid_threshold_m: float = 100.0  # d_th, docs/model.md fill-in
    # kappa_1, kappa_2 (docs/model.md, "Decisions"): with 1 and 1, the first fill-in, a
    # uniform-random policy's UAV reward falls below the paper's reward clip of -5 in 86 % of
    # UAV-slots, so the UAV policy starts with almost no gradient. 0.5 each keeps it inside the clip.
    uav_energy_coef: float = 0.5
    uav_distance_coef: float = 0.5
    penalty_shape: PenaltyShape = PenaltyShape.HINGE
    collision_combine: CollisionCombine = CollisionCombine.PRODUCT

    def __post_init__(self) -> None:
        require_nonnegative(self, ("energy_weight", "uav_energy_weight", "uav_energy_coef", "uav_distance_coef"))
        require_positive(self, ("centroid_threshold_m",))
        require_enum(self, "penalty_shape", PenaltyShape)
        require_enum(self, "collision_combine", CollisionCombine)


@dataclass(frozen=True)
class AgentParams:
    """How the agents' actions map onto the model."""

    # epsilon of the rho_hat range [-epsilon, 1], docs/model.md fill-in: rho = max(rho_hat, 0), so a fifth
    # of the UE's partition action means "compute everything locally".
    rho_hat_margin: float = 0.2

    def __post_init__(self) -> None:
        require_in_range(self, "rho_hat_margin", 0.0, 1.0, high_open=True)


@dataclass(frozen=True)
class SystemParams:
    """Everything the model needs, composed. ``SystemParams()`` is the paper's default scenario."""

    scenario: ScenarioParams = field(default_factory=ScenarioParams)
    tasks: TaskParams = field(default_factory=TaskParams)
    channel: ChannelParams = field(default_factory=ChannelParams)
    compute: ComputeParams = field(default_factory=ComputeParams)
    reward: RewardParams = field(default_factory=RewardParams)
    agent: AgentParams = field(default_factory=AgentParams)
    flight: KinematicLimits = field(default_factory=KinematicLimits)
    power: RotorcraftPowerParams = field(default_factory=RotorcraftPowerParams)

    def __post_init__(self) -> None:
        for name, kind in (
            ("scenario", ScenarioParams),
            ("tasks", TaskParams),
            ("channel", ChannelParams),
            ("compute", ComputeParams),
            ("reward", RewardParams),
            ("agent", AgentParams),
            ("flight", KinematicLimits),
            ("power", RotorcraftPowerParams),
        ):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"SystemParams.{name} must be a {kind.__name__}, got {getattr(self, name)!r}")

    @property
    def deadline_s(self) -> float:
        """t_k^max: the task deadline, the slot length unless TaskParams.deadline_s says otherwise."""
        d = self.tasks.deadline_s
        return self.scenario.slot_s if d is None else d

    @property
    def num_ues(self) -> int:
        return self.scenario.num_ues

    @property
    def num_uavs(self) -> int:
        return self.scenario.num_uavs

    @property
    def region_size_m(self) -> float:
        return self.flight.region_size_m

    @property
    def altitude_m(self) -> float:
        return self.flight.altitude_m

    @property
    def region_diagonal_m(self) -> float:
        return math.sqrt(2.0) * self.flight.region_size_m
