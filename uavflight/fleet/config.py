"""The fleet's own settings: how a slot is flown (``FlightMode``) and the chain's parameters (``FleetConfig``).

Limits, slot length and the airframe's power model come from the caller (the MEC system's parameters), so that
one value lives in one place.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from uavflight.checks import require_enum, require_int_at_least, require_positive
from uavflight.frames import GeoHome
from uavflight.ground.estimator import EstimatorParams
from uavflight.guidance.fence import FenceParams
from uavflight.guidance.separation import SeparationParams
from uavflight.mavlink.codec import MavlinkCodec
from uavflight.mavlink.signing import SIGNING_EPOCH_UNIX_US, SigningConfig
from uavflight.vehicle.battery import BatteryParams
from uavflight.vehicle.multirotor import TelemetryRates
from uavflight.vehicle.params import MultirotorParams, VehicleKernel
from uavflight.vehicle.wind import WindParams

#: 2025-01-01T00:00:00Z in Unix microseconds: the simulated clock's origin (MAVLink signing needs a
#: time after 2015, and a tlog should not start in the future).
DEFAULT_START_TIME_US = 1_735_689_600_000_000


class FlightMode(Enum):
    """How a slot is flown: the paper's kinematics, or the whole ruckig -> MAVLink -> vehicle chain."""

    IDEAL = "ideal"
    RUCKIG = "ruckig"


@dataclass(frozen=True)
class FleetConfig:
    """The flight chain's own settings (limits, slot length and power model come from the caller)."""

    mode: FlightMode = FlightMode.IDEAL
    setpoint_rate_hz: float = 10.0  # docs/design.md: SET_POSITION_TARGET_LOCAL_NED at 10 Hz
    telemetry: TelemetryRates = field(default_factory=TelemetryRates)
    vehicle: MultirotorParams = field(default_factory=MultirotorParams)
    wind: WindParams = field(default_factory=WindParams)
    fence: FenceParams = field(default_factory=FenceParams)
    # The ground's separation guard, in both flight modes (uavflight.guidance.separation; the fleet runs it).
    separation: SeparationParams = field(default_factory=SeparationParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    home: GeoHome = field(default_factory=GeoHome)
    #: A MAVLink signing key file (a passphrase, as MAVProxy's ``signing setup``); None: unsigned.
    signing_key_file: Path | None = None
    start_time_us: int = DEFAULT_START_TIME_US
    # Processes flying the RUCKIG chain, each a slice of the worlds (1: in this process). The chain is
    # per-frame pymavlink work under the GIL, so a second process is how a second core helps. Every
    # world draws from its own streams (uavflight.streams), so the number of workers changes no number.
    workers: int = 1
    # Who packs and parses the frames on the in-memory links: the compiled codec writes the bytes pymavlink
    # writes, for every link of a process in one call (uavflight.mavlink.codec); signed or recorded chains
    # speak through pymavlink whatever this says.
    codec: MavlinkCodec = MavlinkCodec.COMPILED
    # What steps the vehicles' physics: the compiled kernel (uavflight.vehicle.kernel, every vehicle of a
    # process and every step between two events in one call), or numpy, its reference; the same flight to
    # rounding (1e-12 m), the numpy one kept for tests and rl.bench's before-and-after.
    vehicle_kernel: VehicleKernel = VehicleKernel.NUMBA

    def __post_init__(self) -> None:
        require_enum(self, "mode", FlightMode)
        require_enum(self, "codec", MavlinkCodec)
        require_enum(self, "vehicle_kernel", VehicleKernel)
        require_positive(self, ("setpoint_rate_hz",))
        require_int_at_least(self, "start_time_us", SIGNING_EPOCH_UNIX_US)
        require_int_at_least(self, "workers", 1)
        for name, kind in (
            ("telemetry", TelemetryRates),
            ("vehicle", MultirotorParams),
            ("wind", WindParams),
            ("fence", FenceParams),
            ("separation", SeparationParams),
            ("estimator", EstimatorParams),
            ("battery", BatteryParams),
            ("home", GeoHome),
        ):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"FleetConfig.{name} must be a {kind.__name__}, got {getattr(self, name)!r}")

    def signing(self) -> SigningConfig | None:
        return None if self.signing_key_file is None else SigningConfig.from_key_file(self.signing_key_file)
