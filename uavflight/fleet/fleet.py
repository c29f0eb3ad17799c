"""The fleet: B worlds x M UAVs stepped one slot at a time from acceleration commands.

Two modes take the same commands (B, M, 2), accelerations in m/s^2 in the MEC plane with norm <= a_max:

IDEAL, the paper's kinematics (docs/model.md "Flight"): q <- q + v delta + a delta^2 / 2, v <- clip(v + a delta)
to v_max, E_fly = P(||v[n]||) delta. No MAVLink, no vehicle; what the ground knows is the truth.

RUCKIG, the whole chain (docs/design.md, one slot's data path, step 4), per slot:
  1. ``JerkLimitedPlanner`` plans every UAV's jerk-limited reference from its current reference state
     to v + a delta, within v_max, a_max and j_max as norms;
  2. the ground station sends the reference sampled at the setpoint rate as SET_POSITION_TARGET_LOCAL_NED
     over each UAV's MAVLink link (in memory by default);
  3. each simulated multirotor parses its own frames, its cascaded autopilot tracks them at the physics
     rate, and it reports telemetry back over the link at the rates of ``TelemetryRates``;
  4. the ground parses the telemetry and its Kalman filter fuses the noisy position fixes;
  5. the propulsion energy integrates P(||v_air(t)||) over the flown samples at the physics rate.
What the ground knows (``known_xy_m``) is the filter's estimate; the truth is the vehicles' state.

Time is kept in whole physics steps; MAVLink timestamps are Unix microseconds from
``FleetConfig.start_time_us``, a fixed date, so runs (and their tlogs) are reproducible.

Each mode is a backend behind one protocol (``uavflight.fleet.backend``): ``IdealKinematics``, the in-process
``FlightChain``, or ``WorkerChains`` in worker processes; the fleet checks the inputs, keeps the state and the
clock, and hands the rest to its backend.

In either mode the commands first pass the ground's separation guard (``uavflight.guidance.separation``,
``FleetConfig.separation``): it backs off the commands that would bring a pair of UAVs under d_min and reports
which (``SlotFlight.deconflicted``, ``SlotFlight.flown_accel_xy_mps2``) and where the commands as given would
have led (``SlotFlight.intended_xy_m``, ``SlotFlight.unguarded_xy_m``). It runs here in IDEAL mode, on the UAVs'
state, and in each RUCKIG flight chain, on the chain planner's reference state, so that worker processes
guard their own worlds at the same time (pairs are within a world: the same decisions either way).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from uavflight.checks import require_int_at_least
from uavflight.energy import RotorcraftPowerParams
from uavflight.fleet.backend import FlightBackend, make_backend
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.slot_flight import SlotFlight
from uavflight.guidance.limits import KinematicLimits
from uavflight.guidance.separation import IdealMotion, SeparationGuard
from uavflight.kernel_cache import ensure_compiled
from uavflight.mavlink.tlog import TlogWriter
from uavflight.streams import world_seeds


class Fleet:
    """B x M UAVs (see the module docstring).

    ``step(commands)`` flies a slot; ``begin_step(commands)`` then ``finish_step()`` do the same in two
    halves, so that a caller can work while worker processes fly.
    """

    def __init__(
        self,
        num_worlds: int,
        num_uavs: int,
        *,
        limits: KinematicLimits | None = None,
        slot_s: float = 1.0,
        power: RotorcraftPowerParams | None = None,
        config: FleetConfig | None = None,
        recorder: TlogWriter | None = None,
    ) -> None:
        self.num_worlds = num_worlds
        self.num_uavs = num_uavs
        require_int_at_least(self, "num_worlds", 1)
        require_int_at_least(self, "num_uavs", 1)
        if not slot_s > 0:
            raise ValueError(f"slot_s = {slot_s!r}: must be > 0")
        self.limits = limits if limits is not None else KinematicLimits()
        self.power = power if power is not None else RotorcraftPowerParams()
        self.config = config if config is not None else FleetConfig()
        self.slot_s = slot_s
        self.n = num_worlds * num_uavs
        self.mode = self.config.mode
        self._pos = np.zeros((self.n, 3))
        self._vel = np.zeros((self.n, 3))
        self._pos_known = np.zeros((self.n, 3))
        self._vel_known = np.zeros((self.n, 3))
        self._slot_index = 0
        self._in_flight = False
        if self.mode is FlightMode.RUCKIG:
            # Before any worker starts: a fresh machine compiles the chain's kernels once, two processes at a time.
            ensure_compiled()
        self._backend: FlightBackend = make_backend(
            self.config, num_worlds, num_uavs, limits=self.limits, slot_s=slot_s, power=self.power, recorder=recorder
        )
        # The separation guard of IDEAL mode, on the UAVs' own state; a RUCKIG chain guards its worlds itself.
        self._guard: SeparationGuard | None = None
        if self.mode is FlightMode.IDEAL:
            motion = IdealMotion(self.limits, slot_s, self.config.fence)
            self._guard = SeparationGuard(num_worlds, num_uavs, self.config.separation, self.limits, slot_s, motion)
        self._commanded: NDArray | None = None  # the slot in flight's commands as given
        self._flown: NDArray | None = None  # and as the fleet's guard let them through (IDEAL)
        self._deconflicted = np.zeros(self.n, dtype=bool)

    # -- state -----------------------------------------------------------------------------------------
    def _bm(self, rows: NDArray) -> NDArray:
        return rows.reshape(self.num_worlds, self.num_uavs, *rows.shape[1:])

    def true_xy_m(self) -> NDArray[np.float64]:
        """(B, M, 2) true horizontal positions now."""
        return self._bm(self._pos[:, :2].copy())

    def true_vel_xy_mps(self) -> NDArray[np.float64]:
        return self._bm(self._vel[:, :2].copy())

    def known_xy_m(self) -> NDArray[np.float64]:
        """(B, M, 2) the horizontal positions the ground knows now (the filter's estimate in RUCKIG mode)."""
        return self._bm(self._pos_known[:, :2].copy())

    def known_vel_xy_mps(self) -> NDArray[np.float64]:
        return self._bm(self._vel_known[:, :2].copy())

    @property
    def flies_in_process(self) -> bool:
        """Whether this process flies the slots (IDEAL, or the RUCKIG chain without worker processes)."""
        return self._backend.in_process

    @property
    def time_s(self) -> float:
        return self._slot_index * self.slot_s

    def time_us(self) -> int:
        """The simulated clock now, Unix microseconds (the MAVLink time base)."""
        return self.config.start_time_us + round(self.time_s * 1e6)

    # -- episode ---------------------------------------------------------------------------------------
    def reset(self, uav_xy_m: NDArray, seed: int | Sequence[np.random.SeedSequence] | None = None) -> None:
        """Put the UAVs at rest at uav_xy_m (B, M, 2), at the flight altitude; time back to 0.

        seed: one SeedSequence per world, which alone decides its vehicles' gusts and GNSS noise (the
        worker process that flies it and the other worlds change none of its numbers), or a run's seed,
        world i taking uavflight.streams.world_seed_sequences(seed, B)[i] (None: fresh entropy).
        """
        xy = np.asarray(uav_xy_m, dtype=np.float64)
        if xy.shape != (self.num_worlds, self.num_uavs, 2) or not np.all(np.isfinite(xy)):
            raise ValueError(
                f"uav_xy_m must be finite with shape ({self.num_worlds}, {self.num_uavs}, 2), got {xy.shape}"
            )
        if self._in_flight:
            raise RuntimeError("a slot is in flight: finish_step() before reset()")
        seeds = world_seeds(seed, self.num_worlds)
        (self._pos, self._vel), (self._pos_known, self._vel_known) = self._backend.reset(
            xy.reshape(self.n, 2), seeds
        )
        self._slot_index = 0

    # -- one slot --------------------------------------------------------------------------------------
    def step(self, accel_cmd_xy_mps2: NDArray) -> SlotFlight:
        """Fly one slot from commands (B, M, 2) in m/s^2 with norm <= a_max."""
        self.begin_step(accel_cmd_xy_mps2)
        return self.finish_step()

    def begin_step(self, accel_cmd_xy_mps2: NDArray) -> None:
        """Check the commands, deconflict them (the separation guard) and start the slot (worker processes
        fly it while the caller goes on)."""
        if self._in_flight:
            raise RuntimeError("a slot is already in flight: call finish_step()")
        commands = self._checked_commands(accel_cmd_xy_mps2)
        self._commanded, self._flown = commands, None
        if self._guard is not None:
            state = (self._pos[:, :2], self._vel[:, :2], np.zeros((self.n, 2)))
            self._flown, self._deconflicted = self._guard.deconflict(*state, commands)
        self._backend.begin_step(commands if self._flown is None else self._flown)
        self._in_flight = True

    def finish_step(self) -> SlotFlight:
        """The slot started by begin_step, flown."""
        if not self._in_flight:
            raise RuntimeError("no slot in flight: call begin_step() first")
        self._in_flight = False
        flight = self._backend.finish_step()
        assert self._commanded is not None
        commanded, flown, deconflicted = self._commanded, self._flown, self._deconflicted
        if flown is None:  # the chain guarded
            assert flight.flown_accel_xy_mps2 is not None and flight.deconflicted is not None
            flown, deconflicted = flight.flown_accel_xy_mps2.reshape(self.n, 2), flight.deconflicted.reshape(self.n)
        # What the guard took from each command moves the positions the rewards score by the same amount on
        # the paper's kinematics: exactly 0 where it did not act, so they are the backend's own numbers.
        shift = self._bm(0.5 * (commanded - flown) * self.slot_s * self.slot_s)
        flight = dataclasses.replace(
            flight,
            intended_xy_m=flight.intended_xy_m + shift,
            deconflicted=self._bm(deconflicted),
            unguarded_xy_m=flight.pos_xyz_m[..., :2] + shift,
            flown_accel_xy_mps2=self._bm(flown),
        )
        n = self.n
        self._pos, self._vel = flight.pos_xyz_m.reshape(n, 3), flight.vel_xyz_mps.reshape(n, 3)
        self._pos_known = flight.pos_est_xyz_m.reshape(n, 3)
        self._vel_known = flight.vel_est_xyz_mps.reshape(n, 3)
        self._slot_index += 1
        return flight

    def _checked_commands(self, accel_cmd_xy_mps2: NDArray) -> NDArray:
        a = np.asarray(accel_cmd_xy_mps2, dtype=np.float64)
        if a.shape != (self.num_worlds, self.num_uavs, 2):
            raise ValueError(
                f"accel_cmd_xy_mps2 must have shape ({self.num_worlds}, {self.num_uavs}, 2), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError("accel_cmd_xy_mps2 holds NaN or infinite values")
        norm = np.linalg.norm(a, axis=-1)
        over = norm > self.limits.accel_max_mps2 * (1.0 + 1e-9)
        if np.any(over):
            w, m = np.argwhere(over)[0]
            raise ValueError(
                f"accel_cmd_xy_mps2[{w}, {m}] has norm {norm[w, m]:.6g} m/s^2 > a_max = {self.limits.accel_max_mps2}"
            )
        return a.reshape(self.n, 2)

    # -- MAVLink extras --------------------------------------------------------------------------------
    def send_named_values(self, values: dict[str, NDArray]) -> None:
        """NAMED_VALUE_FLOAT from every UAV now (RUCKIG mode): name -> (B, M) values."""
        self._backend.send_named_values({k: np.asarray(v, dtype=np.float64).reshape(self.n) for k, v in values.items()})

    def link_counts(self) -> dict[str, NDArray]:
        """Per-UAV link counters, (B, M) each (RUCKIG mode)."""
        return {k: self._bm(v) for k, v in self._backend.link_counts().items()}

    def close(self) -> None:
        """Stop the worker processes and release the links."""
        self._backend.close()
