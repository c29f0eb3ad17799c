"""The protocol every way of flying the fleet's UAVs implements, and the factory that picks one.

A backend flies n UAVs, whole worlds of ``num_uavs`` in world-major rows, one slot at a time. Its inputs are
checked by the ``Fleet`` (commands (n, 2) m/s^2 in the MEC plane with norm <= a_max, finite start positions);
its slot comes back as a ``SlotFlight`` whose arrays are (worlds, num_uavs, ...). ``begin_step`` may return
before the slot is flown (worker processes fly it while the caller computes); ``finish_step`` returns it.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from uavflight.energy import RotorcraftPowerParams
from uavflight.fleet.chain import FlightChain
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.ideal import IdealKinematics
from uavflight.fleet.slot_flight import SlotFlight
from uavflight.fleet.workers import WorkerChains
from uavflight.guidance.limits import KinematicLimits
from uavflight.mavlink.tlog import TlogWriter

#: (true position (n, 3) m, true velocity (n, 3) m/s), then the same as the ground knows it; MEC frame.
States = tuple[tuple[NDArray[np.float64], NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]


class FlightBackend(Protocol):
    """n UAVs flown one slot at a time (module docstring)."""

    #: Whether the slot is flown in the caller's process (in finish_step, or at once), not by worker processes
    #: while the caller goes on.
    in_process: bool

    def reset(self, uav_xy_m: NDArray[np.float64], seeds: tuple[np.random.SeedSequence, ...]) -> States:
        """UAVs at rest at uav_xy_m (n, 2) at the flight altitude, time 0; the true and known states.

        seeds: one per world, each its vehicles' only source of randomness (uavflight.streams)."""
        ...

    def begin_step(self, accel_cmd_xy_mps2: NDArray[np.float64]) -> None:
        """Start flying one slot from commands (n, 2) m/s^2."""
        ...

    def finish_step(self) -> SlotFlight:
        """The slot started by begin_step, flown."""
        ...

    def send_named_values(self, values: dict[str, NDArray[np.float64]]) -> None:
        """NAMED_VALUE_FLOAT from every UAV now: name -> (n,) values (a MAVLink backend only)."""
        ...

    def link_counts(self) -> dict[str, NDArray[np.int64]]:
        """Per-UAV link counters, (n,) each (a MAVLink backend only)."""
        ...

    def close(self) -> None:
        """Release links and processes."""
        ...


def make_backend(
    config: FleetConfig,
    num_worlds: int,
    num_uavs: int,
    *,
    limits: KinematicLimits,
    slot_s: float,
    power: RotorcraftPowerParams,
    recorder: TlogWriter | None = None,
) -> FlightBackend:
    """The backend the config asks for: IDEAL kinematics, or the RUCKIG chain here or in worker processes."""
    if config.mode is FlightMode.IDEAL:
        if recorder is not None:
            raise ValueError("a tlog recorder needs the MAVLink chain: FlightMode.RUCKIG")
        return IdealKinematics(num_worlds, num_uavs, limits=limits, slot_s=slot_s, power=power, fence=config.fence)
    workers = min(config.workers, num_worlds)
    sysids = [m + 1 for _ in range(num_worlds) for m in range(num_uavs)]
    if workers == 1:
        return FlightChain(
            sysids, num_uavs=num_uavs, limits=limits, slot_s=slot_s, power=power, config=config, recorder=recorder
        )
    if recorder is not None:
        raise ValueError("a tlog recorder records one process's links: use FleetConfig.workers = 1")
    return WorkerChains(workers, sysids, num_uavs=num_uavs, limits=limits, slot_s=slot_s, power=power, config=config)
