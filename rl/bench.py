"""``python -m rl.bench [--json] [--quick] [--only SECTION ...]``: how fast each layer runs here.

Sections and their keys (K = 20 UEs, M = 5 UAVs unless said):
  mavlink  mavlink.encode_frames_per_s, mavlink.parse_frames_per_s (SET_POSITION_TARGET_LOCAL_NED through
           pymavlink over an in-memory pipe, whole frames to MAVLink.decode), mavlink.parse_stream_frames_per_s
           (the same frames as one byte stream through pymavlink's parser, as a UDP link or a tlog gives them)
  flight   flight.{ideal,ruckig}.uav_slots_per_s for B = 8 worlds x M = 5 UAVs, random commands;
           flight.ruckig.workers2.uav_slots_per_s with two worker processes; flight.ruckig.frames_per_uav_slot;
           flight.ruckig.share.{ruckig,mavlink,physics,filter}: the share of an in-process slot spent in
           each, from each part timed alone at the same size (mavlink = frames x their encode+parse cost,
           the remainder is glue)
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
           default n_envs worlds x 200 slots), train.*.share.{env,inference,update}
``--quick`` shrinks every measurement (for the smoke test); its figures are not docs/performance.md's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

import numpy as np

from mec.cli import add_progress_arguments, parse_positive_number, run_cli
from mec.progress import Progress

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
    return {
        "mavlink.encode_frames_per_s": enc,
        "mavlink.parse_frames_per_s": dec,
        "mavlink.parse_stream_frames_per_s": stream_dec,
    }


def bench_flight(seconds: float, quick: bool) -> dict[str, float]:
    from uavflight.fleet.config import FleetConfig, FlightMode
    from uavflight.fleet.fleet import Fleet
    from uavflight.ground.estimator import PositionEstimator
    from uavflight.guidance.limits import KinematicLimits
    from uavflight.guidance.planner import JerkLimitedPlanner
    from uavflight.vehicle.dynamics import FlightRecord, MultirotorBatch

    b, m = (2, 5) if quick else (8, 5)
    n = b * m
    limits = KinematicLimits()
    rng = np.random.default_rng(0)
    out: dict[str, float] = {}
    frames_per_slot = 0.0
    for label, mode, workers in (
        ("ideal", FlightMode.IDEAL, 1),
        ("ruckig", FlightMode.RUCKIG, 1),
        ("ruckig.workers2", FlightMode.RUCKIG, 2),
    ):
        if quick and workers > 1:
            continue
        fleet = Fleet(b, m, limits=limits, config=FleetConfig(mode=mode, workers=workers))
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
        if mode is FlightMode.RUCKIG and workers == 1:
            counts = fleet.link_counts()
            sent = counts["setpoints_accepted"].sum() + counts["fixes"].sum() + counts["telemetry_other"].sum()
            frames_per_slot = float(sent) / (slots[0] * n)
        fleet.close()
    out["flight.ruckig.frames_per_uav_slot"] = frames_per_slot

    # The parts of an in-process RUCKIG slot, each timed alone at the same size.
    per_slot = 1.0 / out["flight.ruckig.uav_slots_per_s"] * n
    planner = JerkLimitedPlanner(n, limits)
    planner.reset(rng.uniform(100, 900, (n, 2)))
    t_ruckig = 1.0 / _rate(lambda: (planner.plan_slot(_random_commands(rng, 1, n, 5.0)[0]), 1)[1], seconds)
    dyn = MultirotorBatch(n)
    dyn.reset(np.column_stack((rng.uniform(0, 900, (n, 2)), np.full(n, -200.0))))
    record = FlightRecord(n, 101)
    zeros = np.zeros((n, 3))

    def physics() -> int:
        record.clear()
        dyn.record_state(record)
        for _ in range(10):
            dyn.set_setpoints(np.ones(n, dtype=bool), dyn.pos_ned_m, zeros, zeros)
            dyn.advance(10, record)
        return 1

    t_physics = 1.0 / _rate(physics, seconds)
    est = PositionEstimator(n)
    clock = [0.0]

    def filt() -> int:
        for _ in range(4):
            clock[0] += 0.25
            est.update(clock[0], np.ones(n, dtype=bool), rng.normal(size=(n, 3)))
        return 1

    t_filter = 1.0 / _rate(filt, seconds)
    mav_rates = bench_mavlink(seconds)
    t_frame = 1.0 / mav_rates["mavlink.encode_frames_per_s"] + 1.0 / mav_rates["mavlink.parse_frames_per_s"]
    t_mavlink = frames_per_slot * n * t_frame
    for key, t in (("ruckig", t_ruckig), ("physics", t_physics), ("filter", t_filter), ("mavlink", t_mavlink)):
        out[f"flight.ruckig.share.{key}"] = t / per_slot
    out["flight.ruckig.share.glue"] = 1.0 - sum(
        out[f"flight.ruckig.share.{k}"] for k in ("ruckig", "physics", "filter", "mavlink")
    )
    return out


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
    for flight in ("ideal", "ruckig"):
        args = ["--flight", flight, "--no-progress"]
        if quick:
            args += ["--ues", "4", "--uavs", "2", "--episode-length", "10", "--n-envs", "2", "--episodes", "2"]
        config = config_from_args(build_parser().parse_args(args))
        with tempfile.TemporaryDirectory() as tmp:
            trainer = Trainer(config, Path(tmp), progress=False)
            result = trainer.run(stop_after_iterations=1)
            trainer.core.close()
        row = result.history[-1]
        out[f"train.{flight}.env_steps_per_s"] = row["sps"]
        for share in ("env", "inference", "update"):
            out[f"train.{flight}.share.{share}"] = row[f"{share}_share"]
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
