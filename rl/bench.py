"""``python -m rl.bench [--json] [--quick] [--only SECTION ...]``: how fast each layer runs here.

Sections and their keys (K = 20 UEs, M = 5 UAVs unless said):
  mavlink  mavlink.encode_frames_per_s, mavlink.parse_frames_per_s (SET_POSITION_TARGET_LOCAL_NED through
           pymavlink over an in-memory pipe, whole frames to MAVLink.decode), mavlink.parse_stream_frames_per_s
           (the same frames as one byte stream through pymavlink's parser, as a UDP link or a tlog gives them);
           mavlink.compiled.{encode,parse}_frames_per_s the same frames through the compiled codec as the chain
           uses it (one per link on 40 links a call: the ground station's batch, the vehicles' poll and uplink
           rule); mavlink.slot.{pymavlink,compiled}.us_per_uav_slot the MAVLink work alone of a RUCKIG UAV-slot
           (its 22 frames built, packed, sent, parsed and read, on 40 links) with each codec
  flight   flight.{ideal,ruckig}.uav_slots_per_s for B = 8 worlds x M = 5 UAVs, random commands;
           flight.ruckig.workers2.uav_slots_per_s with two worker processes; flight.ruckig.frames_per_uav_slot;
           flight.ruckig.share.{ruckig,mavlink,physics,filter}: the share of an in-process slot spent in
           each, from each part timed alone at the same size (mavlink = a slot's frames through the compiled
           codec, as mavlink.slot.compiled times them; the remainder is glue);
           flight.ruckig{,.workers2}.codec_pymavlink.uav_slots_per_s the chain with every frame through
           pymavlink (the old path, FleetConfig.codec); flight.ruckig{,.workers2}.kernel_numpy.uav_slots_per_s
           the same with the vehicles stepped by numpy (the old path, FleetConfig.vehicle_kernel), and
           flight.physics.{numba,numpy}_ms_per_slot the vehicles' slot alone by each; flight.compile_s what
           the first RUCKIG run on a fresh machine spends compiling, two processes at once
           (uavflight.kernel_cache; flight.compile.{vehicle,planner,codec,guard}_s each part's own seconds,
           flight.compile.cpu_s their sum), measured in a fresh interpreter with an empty numba cache; the
           separation guard:
           flight.{ideal,ruckig}.guard_none.uav_slots_per_s without it (SeparationMode.NONE),
           flight.{ideal,ruckig}.guard_numpy.uav_slots_per_s with its numpy reference (the old path,
           SeparationParams.kernel), flight.{ideal,ruckig}.guard.{numba,numpy}_ms_per_slot the guard alone on
           the bench's slots (their inputs recorded from the chain's ground side), flight.ruckig.share.guard
  tracking how well the RUCKIG chain flies (accuracy, not speed): flight.ruckig.tracking_{p95,max}_m, the
           horizontal distance of the flown position from its reference at every physics step, and
           flight.ruckig.altitude_error_max_m, flight.ruckig.estimate_error_{rms,p95}_m (the filter's
           horizontal error at slot ends), over 2 x 5 UAVs and 150 slots of random commands; the same
           at 4 Hz setpoints instead of 10 under flight.ruckig.setpoints4hz.*
  model    mec.model.b{1,256}.world_slots_per_s: channel + computing + rewards of one slot
  env      env.ideal.b{1,256}.world_slots_per_s, env.ruckig.b8.world_slots_per_s (and .workers2, and
           .workers2.setpoints4hz at 4 Hz setpoints instead of 10): whole env steps as the trainer drives
           them, random actions
  train    train.{ideal,ruckig}.env_steps_per_s (world-slots per second with learning, one iteration of the
           default n_envs worlds x 200 slots: b-MAPPO), train.*.share.{env,inference,update}; train.maddpg.*
           the same for MADDPG in IDEAL flight (its iteration with its gradient steps: the warm-up, which makes
           none, is left out), beside train.ideal.* (issue 16: at most 2x slower per env step)
``--quick`` shrinks every measurement (for the smoke test); its figures are not docs/performance.md's.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from mec.cli import add_progress_arguments, parse_positive_number, run_cli
from mec.progress import Progress

if TYPE_CHECKING:  # the sections import what they measure when they run
    from uavflight.fleet.config import FlightMode
    from uavflight.guidance.separation import SeparationKernel

SECTIONS = ("mavlink", "flight", "tracking", "model", "env", "train")
PROG = "python -m rl.bench"


def _rate(fn: Callable[[], int], min_seconds: float) -> float:
    """Calls fn (which returns how many units it did) until min_seconds pass; units per second."""
    units, start = 0, time.perf_counter()
    while True:
        units += fn()
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return units / elapsed


def _random_commands(rng: np.random.Generator, b: int, m: int, a_max: float) -> np.ndarray:
    mag = rng.uniform(0.0, a_max, (b, m))
    ang = rng.uniform(0.0, 2 * np.pi, (b, m))
    return np.stack((mag * np.cos(ang), mag * np.sin(ang)), axis=-1)


def bench_mavlink(seconds: float) -> dict[str, float]:
    from uavflight.mavlink.endpoint import MavEndpoint
    from uavflight.mavlink.links import ByteStream, MemoryPipe
    from uavflight.mavlink.messages import GROUND_COMPID, GROUND_SYSID, VEHICLE_COMPID, setpoint_local_ned

    pipe = MemoryPipe()
    ground = MavEndpoint(pipe.ground, GROUND_SYSID, GROUND_COMPID)
    vehicle = MavEndpoint(pipe.vehicle, 1, VEHICLE_COMPID)
    msg = setpoint_local_ned(1, 0, (1.0, 2.0, -200.0), (3.0, 4.0, 0.0), (0.5, 0.5, 0.0))
    t_us = [1_735_689_600_000_000]

    def encode() -> int:
        for i in range(10):
            t_us[0] += 100_000
            setpoint_local_ned(1, i, (1.0, 2.0, -200.0), (3.0, 4.0, 0.0), (0.5, 0.5, 0.0), into=msg)
            ground.send(msg, t_us[0])
        return 10

    enc = _rate(encode, seconds)
    pipe.vehicle.recv()  # drop what the encoder timing sent

    def parse_rate(endpoint: MavEndpoint) -> float:
        for _ in range(2000):
            encode()
        start = time.perf_counter()
        got = len(endpoint.poll())
        rate = got / (time.perf_counter() - start)
        if got != 20_000:
            raise RuntimeError(f"the parser returned {got} of 20000 frames")
        return rate

    dec = parse_rate(vehicle)
    # The same frames as one byte stream (what a UDP link or a tlog gives): pymavlink's stream parser.
    stream_dec = parse_rate(MavEndpoint(ByteStream(pipe.vehicle), 1, VEHICLE_COMPID))
    out = {
        "mavlink.encode_frames_per_s": enc,
        "mavlink.parse_frames_per_s": dec,
        "mavlink.parse_stream_frames_per_s": stream_dec,
    }
    out.update(_compiled_frames(seconds, _CHAIN_LINKS))
    for codec in ("pymavlink", "compiled"):
        out[f"mavlink.slot.{codec}.us_per_uav_slot"] = 1e6 / _slot_mavlink_rate(codec, _CHAIN_LINKS, seconds)
    return out


#: The links of one process of the bench's RUCKIG chain (B = 8 worlds x M = 5 UAVs).
_CHAIN_LINKS = 40


def _compiled_frames(seconds: float, links: int) -> dict[str, float]:
    """SET_POSITION_TARGET_LOCAL_NED through the compiled codec as the chain uses it: one frame per link, every
    link in one call (the ground station's batch builder, pack and send; the vehicles' poll and uplink rule)."""
    from uavflight.energy import RotorcraftPowerParams
    from uavflight.fleet.config import FleetConfig
    from uavflight.ground.estimator import PositionEstimator
    from uavflight.ground.station import GroundStation
    from uavflight.mavlink.codec import MavlinkCodec
    from uavflight.mavlink.links import MemoryPipe
    from uavflight.vehicle.multirotor import SimulatedMultirotors

    cfg = FleetConfig()
    pipes = [MemoryPipe() for _ in range(links)]
    sysids = list(range(1, links + 1))
    boot_us = cfg.start_time_us
    ground = GroundStation(
        [p.ground for p in pipes], sysids, PositionEstimator(links), boot_time_us=boot_us, codec=MavlinkCodec.COMPILED
    )
    vehicles = SimulatedMultirotors(
        [p.vehicle for p in pipes], sysids, params=cfg.vehicle, wind=cfg.wind, battery=cfg.battery,
        power=RotorcraftPowerParams(), home=cfg.home, boot_time_us=boot_us, seed=np.random.SeedSequence(0),
        codec=MavlinkCodec.COMPILED,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    pos, vel, acc = rng.uniform(-500, 500, (links, 3)), rng.normal(size=(links, 3)), rng.normal(size=(links, 3))
    t_us = [boot_us]

    def encode() -> int:
        t_us[0] += 100_000
        ground.send_setpoints(t_us[0], pos, vel, acc)
        return links

    encode()
    vehicles.receive(t_us[0])  # the first calls load the kernels from numba's cache
    enc = _rate(encode, seconds)
    for p in pipes:
        p.vehicle.recv_chunks()  # drop what the encoder timing sent
    spent, frames = 0.0, 0
    while spent < seconds:
        encode()
        start = time.perf_counter()
        vehicles.receive(t_us[0])
        spent += time.perf_counter() - start
        frames += links
    if vehicles.counts.setpoints_accepted.sum() != frames + links:  # and the warm-up's
        raise RuntimeError("the compiled parser lost frames")
    return {"mavlink.compiled.encode_frames_per_s": enc, "mavlink.compiled.parse_frames_per_s": frames / spent}


def _slot_mavlink_rate(codec_name: str, links: int, seconds: float) -> float:
    """UAV-slots per second of the MAVLink work alone of a RUCKIG slot, with one codec: the frames of a slot
    (10 setpoints; HEARTBEAT both ways, LOCAL_POSITION_NED 4, GLOBAL_POSITION_INT 2, ATTITUDE 2, BATTERY_STATUS
    and POSITION_TARGET_LOCAL_NED 1 each) built, packed, sent, parsed and read by the ground station and the
    vehicles on ``links`` links, at the chain's telemetry ticks (with the filter's updates and the setpoints'
    hand-over to the autopilots, which are small beside it)."""
    from uavflight.energy import RotorcraftPowerParams
    from uavflight.fleet.config import FleetConfig
    from uavflight.ground.estimator import PositionEstimator
    from uavflight.ground.station import GroundStation
    from uavflight.mavlink.codec import MavlinkCodec
    from uavflight.mavlink.links import MemoryPipe
    from uavflight.vehicle.multirotor import SimulatedMultirotors
    from uavflight.vehicle.telemetry import VehicleState

    codec = MavlinkCodec(codec_name)
    cfg = FleetConfig()
    pipes = [MemoryPipe() for _ in range(links)]
    sysids = list(range(1, links + 1))
    vehicles = SimulatedMultirotors(
        [p.vehicle for p in pipes], sysids, params=cfg.vehicle, wind=cfg.wind, battery=cfg.battery,
        power=RotorcraftPowerParams(), home=cfg.home, boot_time_us=cfg.start_time_us,
        seed=np.random.SeedSequence(0), codec=codec,
    )  # fmt: skip
    ground = GroundStation(
        [p.ground for p in pipes], sysids, PositionEstimator(links, cfg.estimator, cfg.vehicle.gnss),
        boot_time_us=cfg.start_time_us, codec=codec,
    )  # fmt: skip
    vehicles.reset(np.column_stack((np.full((links, 2), 500.0), np.full(links, -200.0))))
    rng = np.random.default_rng(0)
    pos, vel = rng.uniform(-500, 500, (links, 3)), rng.normal(size=(links, 3))
    small = rng.normal(size=(links, 3)) * 0.1
    full = np.full(links, 1.0)
    state = VehicleState(
        pos_ned_m=pos, vel_ned_mps=vel, attitude_rad=small, body_rates_radps=small, target_pos_ned_m=pos,
        target_vel_ned_mps=vel, target_acc_ned_mps2=small, battery_energy_used_j=1e4 * full,
        battery_voltage_v=15.2 * full, battery_current_a=12.0 * full, battery_remaining_frac=0.9 * full,
        battery_charge_used_c=400.0 * full,
    )  # fmt: skip
    # the telemetry due at the setpoints 0, 3 (0.25 s after 0.3 s: the next step's tick), 5 and 8 of a 1 s slot
    ticks = {
        0: {"heartbeat", "local_position", "global_position", "attitude", "battery", "position_target"},
        3: {"local_position"},
        5: {"local_position", "global_position", "attitude"},
        8: {"local_position"},
    }
    slot = [0]

    def one_slot() -> int:
        t0 = cfg.start_time_us + slot[0] * 1_000_000
        slot[0] += 1
        for k in range(10):
            t = t0 + k * 100_000
            ground.send_setpoints(t, pos, vel, small)
            vehicles.receive(t)
            due = ticks.get(k)
            if due:
                if "heartbeat" in due:
                    ground.send_heartbeat(t)
                vehicles.telemetry.send(t, due, state)
                ground.receive(t)
        return links

    one_slot()
    return _rate(one_slot, seconds)


# Compiles every numba kernel the flight chain runs, each module's warm_up timing its own compilation.
_COMPILE_PROBE = """
import json
from uavflight.kernel_cache import compile_kernels
print(json.dumps(compile_kernels()))
"""


def bench_compile() -> dict[str, float]:
    """flight.compile_s: what the first RUCKIG run on a fresh machine spends compiling (numba, once: later runs
    load the cache), uavflight.kernel_cache's two processes at once, timed in a fresh interpreter whose numba
    cache is an empty folder of its own (NUMBA_CACHE_DIR), so that the user's cache is neither read nor touched;
    flight.compile.{vehicle,planner,codec,guard}_s its parts (each process's own seconds, so they add up to
    more than the wall time), flight.compile.cpu_s their sum."""
    from uavflight.kernel_cache import part_seconds

    with tempfile.TemporaryDirectory(prefix="uavmec-numba-") as cache:
        env = os.environ | {"NUMBA_CACHE_DIR": cache}
        done = subprocess.run(
            [sys.executable, "-c", _COMPILE_PROBE], env=env, capture_output=True, text=True, check=False
        )
    if done.returncode != 0:
        raise RuntimeError(f"compiling the kernels in a fresh interpreter failed:\n{done.stderr}")
    seconds = json.loads(done.stdout.strip().splitlines()[-1])
    out = {f"flight.compile.{name}_s": float(value) for name, value in part_seconds(seconds).items()}
    out["flight.compile.cpu_s"] = sum(out.values())
    out["flight.compile_s"] = float(seconds["wall"])
    return out


def bench_flight(seconds: float, quick: bool) -> dict[str, float]:
    from uavflight.fleet.config import FleetConfig, FlightMode
    from uavflight.fleet.fleet import Fleet
    from uavflight.ground.estimator import PositionEstimator
    from uavflight.guidance.limits import KinematicLimits
    from uavflight.guidance.planner import JerkLimitedPlanner
    from uavflight.guidance.separation import SeparationKernel, SeparationMode, SeparationParams
    from uavflight.mavlink.codec import MavlinkCodec
    from uavflight.vehicle.battery import BatteryParams
    from uavflight.vehicle.dynamics import FlightRecord, MultirotorBatch
    from uavflight.vehicle.params import VehicleKernel

    b, m = (2, 5) if quick else (8, 5)
    n = b * m
    limits = KinematicLimits()
    rng = np.random.default_rng(0)
    out: dict[str, float] = bench_compile()
    frames_per_slot = 0.0
    numpy_kernel = {"vehicle_kernel": VehicleKernel.NUMPY}  # the vehicles as numpy steps them (the old path)
    pymavlink = {"codec": MavlinkCodec.PYMAVLINK}  # every frame through pymavlink's Python codec (the old path)
    guard_numpy = {"separation": SeparationParams(kernel=SeparationKernel.NUMPY)}  # the guard's old path
    guard_none = {"separation": SeparationParams(mode=SeparationMode.NONE)}
    for label, mode, workers, extra in (
        ("ideal", FlightMode.IDEAL, 1, {}),
        ("ideal.guard_numpy", FlightMode.IDEAL, 1, guard_numpy),
        ("ideal.guard_none", FlightMode.IDEAL, 1, guard_none),
        ("ruckig", FlightMode.RUCKIG, 1, {}),
        ("ruckig.guard_numpy", FlightMode.RUCKIG, 1, guard_numpy),
        ("ruckig.guard_none", FlightMode.RUCKIG, 1, guard_none),
        ("ruckig.kernel_numpy", FlightMode.RUCKIG, 1, numpy_kernel),
        ("ruckig.codec_pymavlink", FlightMode.RUCKIG, 1, pymavlink),
        ("ruckig.workers2", FlightMode.RUCKIG, 2, {}),
        ("ruckig.workers2.kernel_numpy", FlightMode.RUCKIG, 2, numpy_kernel),
        ("ruckig.workers2.codec_pymavlink", FlightMode.RUCKIG, 2, pymavlink),
    ):
        if quick and (workers > 1 or extra):
            continue
        fleet = Fleet(b, m, limits=limits, config=FleetConfig(mode=mode, workers=workers, **extra))
        fleet.reset(rng.uniform(100, 900, (b, m, 2)), seed=0)
        slots = [0]

        def step(fleet: Fleet = fleet, slots: list = slots) -> int:
            fleet.step(_random_commands(rng, b, m, limits.accel_max_mps2))
            slots[0] += 1
            if slots[0] % 150 == 0:
                fleet.reset(rng.uniform(100, 900, (b, m, 2)), seed=slots[0])
            return n

        step()
        out[f"flight.{label}.uav_slots_per_s"] = _rate(step, seconds)
        if mode is FlightMode.RUCKIG and workers == 1 and not extra:
            # counted over slots of one episode of their own: a reset (every 150 slots above) starts the links anew
            fleet.reset(rng.uniform(100, 900, (b, m, 2)), seed=1)
            for _ in range(20):
                fleet.step(_random_commands(rng, b, m, limits.accel_max_mps2))
            counts = fleet.link_counts()
            sent = counts["setpoints_accepted"].sum() + counts["fixes"].sum() + counts["telemetry_other"].sum()
            frames_per_slot = float(sent) / (20 * n)
        fleet.close()
    out["flight.ruckig.frames_per_uav_slot"] = frames_per_slot

    # The parts of an in-process RUCKIG slot, each timed alone at the same size.
    per_slot = 1.0 / out["flight.ruckig.uav_slots_per_s"] * n
    planner = JerkLimitedPlanner(n, limits)
    planner.reset(rng.uniform(100, 900, (n, 2)))
    t_ruckig = 1.0 / _rate(lambda: (planner.plan_slot(_random_commands(rng, 1, n, 5.0)[0]), 1)[1], seconds)
    record = FlightRecord(n, 101)
    zeros = np.zeros((n, 3))
    for kernel in VehicleKernel:
        # As the chain flies a slot: ten setpoints, the steps between them, recorded, the packs drawn from.
        dyn = MultirotorBatch(n, battery=BatteryParams(), kernel=kernel)
        dyn.reset(np.column_stack((rng.uniform(0, 900, (n, 2)), np.full(n, -200.0))))

        def physics(dyn: MultirotorBatch = dyn) -> int:
            record.clear()
            dyn.record_state(record)
            for _ in range(10):
                dyn.set_setpoints(np.ones(n, dtype=bool), dyn.pos_ned_m, zeros, zeros)
                dyn.advance(10, record)
            return 1

        physics()  # the compiled kernel's first call loads it from numba's cache
        out[f"flight.physics.{kernel.value}_ms_per_slot"] = 1e3 / _rate(physics, seconds)
    t_physics = out[f"flight.physics.{VehicleKernel.NUMBA.value}_ms_per_slot"] / 1e3
    est = PositionEstimator(n)
    clock = [0.0]

    def filt() -> int:
        for _ in range(4):
            clock[0] += 0.25
            est.update(clock[0], np.ones(n, dtype=bool), rng.normal(size=(n, 3)))
        return 1

    t_filter = 1.0 / _rate(filt, seconds)
    t_mavlink = n / _slot_mavlink_rate(MavlinkCodec.COMPILED.value, n, seconds)
    for flight_mode in FlightMode:
        for kernel in SeparationKernel:
            guard_ms = _guard_ms_per_slot(flight_mode, kernel, b, m, 30 if quick else 150, seconds)
            out[f"flight.{flight_mode.value}.guard.{kernel.value}_ms_per_slot"] = guard_ms
    t_guard = out["flight.ruckig.guard.numba_ms_per_slot"] / 1e3
    parts = (
        ("ruckig", t_ruckig), ("physics", t_physics), ("filter", t_filter), ("mavlink", t_mavlink), ("guard", t_guard)
    )  # fmt: skip
    for key, t in parts:
        out[f"flight.ruckig.share.{key}"] = t / per_slot
    out["flight.ruckig.share.glue"] = 1.0 - sum(out[f"flight.ruckig.share.{key}"] for key, _ in parts)
    return out


def _guard_ms_per_slot(mode: FlightMode, kernel: SeparationKernel, b: int, m: int, slots: int, seconds: float) -> float:
    """The separation guard alone, ms a slot, on the inputs of an episode of the bench's fleet (B x M UAVs from
    uniform starts, random commands) as the fleet hands them over, recorded first: the paper's kinematics' states
    (IDEAL); the reference states of the chain's ground side, its fence and planner (RUCKIG)."""
    from uavflight.fleet.config import FleetConfig, FlightMode
    from uavflight.guidance.fence import FenceMode, fence_command
    from uavflight.guidance.limits import KinematicLimits
    from uavflight.guidance.planner import JerkLimitedPlanner
    from uavflight.guidance.separation import (
        IdealMotion,
        MotionModel,
        ReferenceMotion,
        SeparationGuard,
        SeparationParams,
    )

    limits, cfg = KinematicLimits(), FleetConfig()
    motion: MotionModel = (
        IdealMotion(limits, 1.0, cfg.fence)
        if mode is FlightMode.IDEAL
        else ReferenceMotion(limits, 1.0, cfg.setpoint_rate_hz, cfg.fence)
    )
    recorder, timed = (SeparationGuard(b, m, SeparationParams(kernel=kernel), limits, 1.0, motion) for _ in range(2))
    rng = np.random.default_rng(0)
    pos = rng.uniform(100, 900, (b * m, 2))
    vel, acc = np.zeros_like(pos), np.zeros_like(pos)
    planner = JerkLimitedPlanner(b * m, limits, 1.0, cfg.setpoint_rate_hz)
    planner.reset(pos)
    inputs = []
    for _ in range(slots):
        commands = _random_commands(rng, b, m, limits.accel_max_mps2).reshape(-1, 2)
        if mode is FlightMode.RUCKIG:
            pos, vel, acc = planner.state
        inputs.append((pos, vel, acc, commands))
        flown, _ = recorder.deconflict(pos, vel, acc, commands)
        if mode is FlightMode.IDEAL:
            _, (pos, vel, acc) = motion.first_slot((pos, vel, acc), flown)
            continue
        if cfg.fence.mode is FenceMode.REGION:
            flown, _ = fence_command(pos, vel, acc, flown, 1.0, limits.region_size_m, limits.accel_max_mps2,
                                     limits.jerk_max_mps3, cfg.fence)  # fmt: skip
        planner.plan_slot(flown)
    spent, done = 0.0, 0
    while spent < seconds:
        start = time.perf_counter()
        for state_and_commands in inputs:
            timed.deconflict(*state_and_commands)
        spent += time.perf_counter() - start
        done += len(inputs)
    return 1e3 * spent / done


def bench_tracking(quick: bool) -> dict[str, float]:
    out = _tracking(quick, 10.0, "flight.ruckig")
    if not quick:
        out.update(_tracking(quick, 4.0, "flight.ruckig.setpoints4hz"))
    return out


def _tracking(quick: bool, setpoint_rate_hz: float, prefix: str) -> dict[str, float]:
    from uavflight.fleet.config import FleetConfig, FlightMode
    from uavflight.fleet.fleet import Fleet
    from uavflight.guidance.limits import KinematicLimits

    b, m, slots = (1, 2, 10) if quick else (2, 5, 150)
    limits = KinematicLimits()
    rng = np.random.default_rng(7)
    config = FleetConfig(mode=FlightMode.RUCKIG, setpoint_rate_hz=setpoint_rate_hz)
    fleet = Fleet(b, m, limits=limits, config=config)
    fleet.reset(rng.uniform(200, 800, (b, m, 2)), seed=7)
    errors, altitude, estimate = [], [], []
    for _ in range(slots):
        flight = fleet.step(_random_commands(rng, b, m, limits.accel_max_mps2))
        ref_xy, _, _ = flight.reference.sample(flight.times_s - flight.slot_start_s)
        flown = flight.flown_pos_xyz_m.reshape(b * m, -1, 3)
        errors.append(np.linalg.norm(flown[..., :2] - ref_xy, axis=-1).ravel())
        altitude.append(np.abs(flown[..., 2] - limits.altitude_m).ravel())
        estimate.append(np.linalg.norm(flight.pos_est_xyz_m[..., :2] - flight.pos_xyz_m[..., :2], axis=-1).ravel())
    fleet.close()
    err, alt, est = (np.concatenate(x) for x in (errors, altitude, estimate))
    return {
        f"{prefix}.tracking_p95_m": float(np.percentile(err, 95)),
        f"{prefix}.tracking_max_m": float(err.max()),
        f"{prefix}.altitude_error_max_m": float(alt.max()),
        f"{prefix}.estimate_error_rms_m": float(np.sqrt(np.mean(est**2))),
        f"{prefix}.estimate_error_p95_m": float(np.percentile(est, 95)),
    }


def bench_model(seconds: float, quick: bool) -> dict[str, float]:
    from mec.channel import draw_channel_state
    from mec.heuristic import heuristic_decisions
    from mec.outcome import evaluate_slot
    from mec.params import SystemParams
    from mec.rewards import compute_rewards
    from mec.scenario import draw_positions
    from mec.tasks import draw_tasks

    params = SystemParams()
    out = {}
    for b in (1, 16) if quick else (1, 256):
        rng = np.random.default_rng(0)
        ue, uav = draw_positions(rng, b, params)
        tasks = draw_tasks(rng, b, params)
        channel = draw_channel_state(params, ue, uav, uav, rng)
        decisions = heuristic_decisions(params, ue, uav, channel, tasks)
        fly = np.full((b, params.num_uavs), 138.1)

        def slot(b: int = b, ue=ue, uav=uav, tasks=tasks, decisions=decisions, fly=fly, rng=rng) -> int:
            ch = draw_channel_state(params, ue, uav, uav, rng)
            outcome = evaluate_slot(params, ue, ch, tasks, decisions)
            compute_rewards(params, outcome, decisions, ue, uav, fly)
            return b

        out[f"mec.model.b{b}.world_slots_per_s"] = _rate(slot, seconds)
    return out


def _env_rate(config, b: int, seconds: float) -> float:
    from mec.core import MecCore

    core = MecCore(config, num_worlds=b)
    core.reset(0)
    rng = np.random.default_rng(0)
    lay = core.layout
    ue = rng.uniform(size=(b, lay.num_ues, lay.ue_action_dim))
    uav = rng.uniform(size=(b, lay.num_uavs, lay.uav_action_dim))
    episodes = [0]

    def step() -> int:
        core.ue_observations()
        core.state()
        core.act_ues(ue)
        core.uav_observations()
        core.state()
        if core.act_uavs(uav).truncated:
            episodes[0] += 1
            core.reset(episodes[0])
        return b

    step()
    rate = _rate(step, seconds)
    core.close()
    return rate


def bench_env(seconds: float, quick: bool) -> dict[str, float]:
    import dataclasses

    from mec.core import EnvConfig
    from uavflight.fleet.config import FleetConfig, FlightMode

    ideal = EnvConfig()
    ruckig = dataclasses.replace(ideal, fleet=FleetConfig(mode=FlightMode.RUCKIG))
    out = {
        "env.ideal.b1.world_slots_per_s": _env_rate(ideal, 1, seconds),
        f"env.ideal.b{16 if quick else 256}.world_slots_per_s": _env_rate(ideal, 16 if quick else 256, seconds),
        f"env.ruckig.b{2 if quick else 8}.world_slots_per_s": _env_rate(ruckig, 2 if quick else 8, seconds),
    }
    if not quick:
        two = dataclasses.replace(ruckig, fleet=FleetConfig(mode=FlightMode.RUCKIG, workers=2))
        out["env.ruckig.b8.workers2.world_slots_per_s"] = _env_rate(two, 8, seconds)
        # The cheapest cut of the MAVLink work measured: setpoints at the LOCAL_POSITION_NED rate (docs/performance.md).
        four = dataclasses.replace(two, fleet=dataclasses.replace(two.fleet, setpoint_rate_hz=4.0))
        out["env.ruckig.b8.workers2.setpoints4hz.world_slots_per_s"] = _env_rate(four, 8, seconds)
    return out


def bench_train(quick: bool) -> dict[str, float]:
    import tempfile
    from pathlib import Path

    from rl.train import build_parser, config_from_args
    from rl.trainer import Trainer

    out = {}
    # MADDPG without its warm-up: the iteration measured then ends with the gradient steps every later one has.
    maddpg = ["--flight", "ideal", "--algo", "maddpg", "--set", "maddpg.warmup_episodes=0"]
    for label, run in (("ideal", ["--flight", "ideal"]), ("ruckig", ["--flight", "ruckig"]), ("maddpg", maddpg)):
        args = [*run, "--no-progress"]
        if quick:
            args += ["--ues", "4", "--uavs", "2", "--episode-length", "10", "--n-envs", "2", "--episodes", "2"]
        config = config_from_args(build_parser().parse_args(args))
        with tempfile.TemporaryDirectory() as tmp:
            trainer = Trainer(config, Path(tmp), progress=False)
            result = trainer.run(stop_after_iterations=1)
            trainer.core.close()
        row = result.history[-1]
        out[f"train.{label}.env_steps_per_s"] = row["sps"]
        for share in ("env", "inference", "update"):
            out[f"train.{label}.share.{share}"] = row[f"{share}_share"]
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object of figures keyed by name")
    p.add_argument("--quick", action="store_true", help="tiny sizes and short timings (a smoke test)")
    p.add_argument("--only", nargs="+", choices=SECTIONS, help="run only these sections")
    p.add_argument(
        "--seconds", type=parse_positive_number, help="minimum timing per figure (> 0; default 3, quick 0.2)"
    )
    add_progress_arguments(p)
    return p


def _run(args: argparse.Namespace) -> int:
    seconds = args.seconds if args.seconds is not None else (0.2 if args.quick else 3.0)
    import torch

    torch.set_num_threads(1)
    sections = args.only or list(SECTIONS)
    figures: dict[str, float] = {}
    printed: set[str] = set()
    print(
        f"{PROG}: sections {', '.join(sections)}, at least {seconds:g} s per figure; the figures go to stdout"
        + (" as one JSON object at the end" if args.json else ", each section's as it ends"),
        file=sys.stderr,
        flush=True,
    )
    progress = Progress(
        len(sections), unit="sections", desc="bench", enabled=not args.no_progress, log_every_s=args.log_every
    )
    with progress:
        for section in sections:
            progress.update(0, now=section)
            if section == "mavlink":
                figures.update(bench_mavlink(seconds))
            elif section == "flight":
                figures.update(bench_flight(seconds, args.quick))
            elif section == "tracking":
                figures.update(bench_tracking(args.quick))
            elif section == "model":
                figures.update(bench_model(seconds, args.quick))
            elif section == "env":
                figures.update(bench_env(seconds, args.quick))
            elif section == "train":
                figures.update(bench_train(args.quick))
            if not args.json:
                prefix = {"model": "mec", "tracking": "flight"}.get(section, section)
                for key in sorted(k for k in figures if k.split(".")[0] == prefix and k not in printed):
                    progress.write(f"{key:<48} {figures[key]:>12.4g}")
                    printed.add(key)
            progress.update(1, done=section)
    if args.json:
        print(json.dumps(figures))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
