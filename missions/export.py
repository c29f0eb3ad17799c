"""``python -m missions.export``: fly one episode and write it out for the tools of the field.

    python -m missions.export (--checkpoint PATH | --policy heuristic|hover|random) [--flight ruckig|ideal]
        [--seed S] [--ues K] [--uavs M] [--slots N] [--home LAT,LON,ALT] [--signing-key FILE]
        --out mission.tlog [--plan-dir DIR] [--summary mission.json]

writes
  * ``mission.tlog``: the whole MAVLink 2 stream as the links carried it, both directions, recorded by
    the ground side: SET_POSITION_TARGET_LOCAL_NED from the ground (system 255) to each UAV, every UAV's
    telemetry (HEARTBEAT, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE, BATTERY_STATUS,
    POSITION_TARGET_LOCAL_NED) with one sysid per UAV (1..M), each frame at the simulated time it was
    sent, from FleetConfig.start_time_us (2025-01-01T00:00:00Z: not in the future); and after every slot
    the MEC state of each UAV as NAMED_VALUE_FLOAT (``NAMED_VALUES``);
  * with ``--plan-dir``, per UAV, ``uav<sysid>.plan`` (QGroundControl) and ``uav<sysid>.waypoints``
    (QGC WPL 110) of the reference at the slot boundaries, from the same home (``missions.plans``);
  * the summary JSON (default: the tlog's path with .json): episode figures, files, message counts per
    type and per system, the link counters, the limits the flight was flown under (``missions.validate
    --limits`` reads them), the export's and the environment's whole configs, and ``stream``, which
    says what the tlog is.

``--flight ruckig`` (the default) records the real chain: ruckig references, MAVLink links, simulated
multirotors, noisy telemetry. ``--flight ideal`` is the paper's kinematics, which has no MAVLink chain;
its tlog is synthesised from the exact motion (``missions.ideal_stream``) and its summary says so
(stream.kind = "synthesised"). ``--signing-key`` signs every frame with MAVLink 2 signing (the key file
is a MAVProxy-style passphrase) and makes the simulated vehicles refuse unsigned setpoints.

Files are written atomically: a run that fails leaves no file behind, neither half a tlog nor a summary
of a tlog that is not there. Exit status 0 on success, 2 for bad arguments or inputs (with a message).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from mec.config_io import to_jsonable, write_json_atomic
from mec.core import EnvConfig, MecCore
from mec.episode_stats import SlotInfo
from missions.ideal_stream import IdealStream
from missions.plans import build_mission, plan_text, wpl_text
from missions.policies import (
    CentroidHeuristicController,
    ExportPolicy,
    hover_controller,
    random_controller,
)
from missions.tlog_tracks import TlogTracks, read_tracks
from uavflight.atomic import write_bytes_atomic
from uavflight.checks import require_enum, require_int_at_least
from uavflight.fleet import FlightMode
from uavflight.frames import GeoHome
from uavflight.tlog import TlogWriter

if TYPE_CHECKING:
    from rl.rollout import Controller

SUMMARY_FORMAT = "uavmec-mission-v1"

#: NAMED_VALUE_FLOAT sent by every UAV after every slot (names: MAVLink's 10 characters at most).
NAMED_VALUES = {
    "served": "UEs associated with the UAV in the slot",
    "offload_Mb": "Mbit offloaded to the UAV in the slot: the sum of rho_k d_k over the UEs it serves",
    "e_comp_J": "the UAV's computing energy in the slot, J",
    "e_fly_J": "the UAV's propulsion energy in the slot, J",
}

_STREAM_FLOWN = (
    "flown: ruckig jerk-limited references sent as MAVLink setpoints to simulated multirotors, whose "
    "telemetry (GNSS-like fix noise) came back over the same links; recorded by the ground side"
)
_STREAM_SYNTHESISED = (
    "synthesised: --flight ideal (the paper's kinematics) has no MAVLink chain, so this stream was "
    "encoded from the exact piecewise-quadratic motion, without a vehicle and without noise"
)


@dataclass(frozen=True)
class ExportConfig:
    """One export. None means "the scenario's": the checkpoint's for a checkpoint, else the defaults."""

    out: Path
    policy: ExportPolicy = ExportPolicy.HEURISTIC
    checkpoint: Path | None = None
    flight: FlightMode = FlightMode.RUCKIG
    seed: int = 0
    num_ues: int | None = None
    num_uavs: int | None = None
    num_slots: int | None = None
    home: GeoHome | None = None
    plan_dir: Path | None = None
    summary: Path | None = None  # None: out with the suffix .json
    signing_key_file: Path | None = None

    def __post_init__(self) -> None:
        require_enum(self, "policy", ExportPolicy)
        require_enum(self, "flight", FlightMode)
        require_int_at_least(self, "seed", 0)
        for name in ("num_ues", "num_uavs", "num_slots"):
            if getattr(self, name) is not None:
                require_int_at_least(self, name, 1)
        if (self.policy is ExportPolicy.CHECKPOINT) != (self.checkpoint is not None):
            raise ValueError(
                f"ExportConfig.checkpoint = {self.checkpoint!r}: give a checkpoint exactly when policy is "
                f"ExportPolicy.CHECKPOINT (policy = {self.policy})"
            )
        if self.home is not None and not isinstance(self.home, GeoHome):
            raise ValueError(f"ExportConfig.home = {self.home!r}: must be a GeoHome or None")

    @property
    def summary_path(self) -> Path:
        return self.summary if self.summary is not None else self.out.with_suffix(".json")


@dataclass
class ExportResult:
    """What an export wrote: the summary (as written to its file) and where."""

    summary: dict[str, Any]
    tlog: Path
    summary_path: Path
    plan_files: list[Path] = field(default_factory=list)


def offloaded_mbit(info: SlotInfo, size_bits: NDArray, num_uavs: int) -> NDArray[np.float64]:
    """(B, M) Mbit offloaded to each UAV in a slot: sum over its UEs of rho_k d_k.

    size_bits: (B, K) the slot's task sizes (read before the slot is finished: the core then draws the
    next slot's tasks).
    """
    served = info.ue_association[..., None] == np.arange(num_uavs)  # (B, K, M)
    return np.einsum("bkm,bk->bm", served, info.ue_rho * size_bits) / 1e6


def named_values(info: SlotInfo, size_bits: NDArray, num_uavs: int) -> dict[str, NDArray[np.float64]]:
    """The slot's NAMED_VALUES, name -> (B, M)."""
    return {
        "served": info.uav_num_served.astype(np.float64),
        "offload_Mb": offloaded_mbit(info, size_bits, num_uavs),
        "e_comp_J": info.uav_energy_compute_j,
        "e_fly_J": info.uav_energy_fly_j,
    }


def _scenario(config: ExportConfig) -> tuple[EnvConfig, Controller]:
    """The environment to fly and the controller that flies it."""
    if config.policy is ExportPolicy.CHECKPOINT:
        # torch is imported only for a checkpoint: the other policies need none of it.
        from rl.rollout import PolicyController
        from rl.trainer import load_policy

        train_config, ue, uav = load_policy(config.checkpoint)
        env = train_config.env
        for option, given, trained in (
            ("--ues", config.num_ues, env.params.num_ues),
            ("--uavs", config.num_uavs, env.params.num_uavs),
        ):
            if given is not None and given != trained:
                raise ValueError(
                    f"{option} {given}: checkpoint {config.checkpoint} was trained with {trained} (its networks' "
                    f"input and output sizes depend on it); leave {option} out or give {trained}"
                )
        controller: Controller = PolicyController(ue, uav, deterministic=True)
    else:
        env = EnvConfig()
        controller = {
            ExportPolicy.HEURISTIC: CentroidHeuristicController,
            ExportPolicy.HOVER: hover_controller,
            ExportPolicy.RANDOM: lambda: random_controller(config.seed),
        }[config.policy]()
    scenario = env.params.scenario
    changes = {
        name: value
        for name, value in (
            ("num_ues", config.num_ues),
            ("num_uavs", config.num_uavs),
            ("num_slots", config.num_slots),
        )
        if value is not None
    }
    params = dataclasses.replace(env.params, scenario=dataclasses.replace(scenario, **changes))
    fleet_changes: dict[str, Any] = {"mode": config.flight, "workers": 1}  # a recorder records one process
    if config.home is not None:
        fleet_changes["home"] = config.home
    if config.signing_key_file is not None:
        fleet_changes["signing_key_file"] = config.signing_key_file
    fleet = dataclasses.replace(env.fleet, **fleet_changes)
    now_us = time.time_ns() // 1000
    if fleet.start_time_us > now_us:
        raise ValueError(
            f"FleetConfig.start_time_us = {fleet.start_time_us}: a tlog must not start in the future (now {now_us})"
        )
    return EnvConfig(params=params, fleet=fleet), controller


def export_mission(config: ExportConfig) -> ExportResult:
    """Fly one episode of world 0 and write the tlog, the plans and the summary (module docstring).

    Raises ValueError (or OSError) for inputs that do not fit; on any failure no file is left behind.
    """
    started = time.perf_counter()
    env, controller = _scenario(config)
    signing = env.fleet.signing()  # reads the key file now: a bad one fails before anything is written
    written: list[Path] = []
    recorder = TlogWriter(config.out)
    try:
        flown = _fly(env, controller, recorder, config.seed)
        recorder.close()
        written.append(config.out)
        tracks = read_tracks(config.out, signing=signing)  # reads back what was written, checking signatures
        plan_files = _write_plans(config, env, flown.boundary_xy_m, written)
        summary = _summary(config, env, flown, tracks, plan_files, signed=signing is not None)
        summary["wall_s"] = time.perf_counter() - started
        write_json_atomic(config.summary_path, summary)
        written.append(config.summary_path)
    except BaseException:
        recorder.abort()
        for path in written:
            path.unlink(missing_ok=True)
        raise
    return ExportResult(summary, config.out, config.summary_path, plan_files)


@dataclass(frozen=True)
class _Flown:
    """One exported episode: its summary, the reference at the slot boundaries (M, N + 1, 2) in metres,
    and the link counters ((M,) each; None in IDEAL mode)."""

    episode: dict[str, float]
    boundary_xy_m: NDArray[np.float64]
    link_counts: dict[str, list[int]] | None


def _fly(env: EnvConfig, controller: Controller, recorder: TlogWriter, seed: int) -> _Flown:
    """Fly the episode, recording its stream: the chain's own in RUCKIG mode, a synthesised one in IDEAL."""
    params = env.params
    m = params.num_uavs
    ruckig = env.flight is FlightMode.RUCKIG
    core = MecCore(env, num_worlds=1, recorder=recorder if ruckig else None)
    stream = None
    try:
        if not ruckig:
            stream = IdealStream(
                m,
                slot_s=params.scenario.slot_s,
                altitude_m=params.altitude_m,
                config=env.fleet,
                power=params.power,
                recorder=recorder,
            )
        core.reset(seed)
        boundary_xy = [core.fleet.true_xy_m()[0]]
        if stream is not None:
            stream.reset(boundary_xy[0])
        while True:
            size_bits = core.tasks.size_bits  # this slot's: act_uavs draws the next slot's tasks
            core.act_ues(controller.ue_actions(core, core.ue_observations()))
            result = core.act_uavs(controller.uav_actions(core, core.uav_observations()))
            flight = core.last_flight
            values = named_values(result.info, size_bits, m)
            if stream is None:
                core.fleet.send_named_values(values)
                boundary_xy.append(flight.reference.end_pos_xy_m.reshape(1, m, 2)[0])
            else:
                stream.fly_slot(core.slot - 1, flight)
                since_start_us = core.fleet.time_us() - env.fleet.start_time_us
                stream.send_named_values(since_start_us, {k: v[0] for k, v in values.items()})
                boundary_xy.append(flight.pos_xyz_m[0, :, :2])
            # Nothing later is stamped before the slot's end: write out what is older.
            recorder.flush_until(core.fleet.time_us())
            if result.truncated:
                break
        counts = None
        if ruckig:
            counts = {name: c[0].tolist() for name, c in core.fleet.link_counts().items()}
        return _Flown(result.episode.world(0), np.stack(boundary_xy, axis=1), counts)
    finally:
        if stream is not None:
            stream.close()
        core.close()


def _summary(
    config: ExportConfig,
    env: EnvConfig,
    flown: _Flown,
    tracks: TlogTracks,
    plan_files: list[Path],
    *,
    signed: bool,
) -> dict[str, Any]:
    """The summary JSON of an export (module docstring)."""
    params = env.params
    ruckig = env.flight is FlightMode.RUCKIG
    start_us = env.fleet.start_time_us
    return {
        "format": SUMMARY_FORMAT,
        "stream": {
            "kind": "flown" if ruckig else "synthesised",
            "description": _STREAM_FLOWN if ruckig else _STREAM_SYNTHESISED,
        },
        "flight": env.flight.value,
        "policy": config.policy.value,
        "checkpoint": None if config.checkpoint is None else str(config.checkpoint),
        "seed": config.seed,
        "ues": params.num_ues,
        "uavs": params.num_uavs,
        "slots": params.scenario.num_slots,
        "slot_s": params.scenario.slot_s,
        "sysids": list(range(1, params.num_uavs + 1)),
        "start_time_unix_us": start_us,
        "start_time_utc": datetime.fromtimestamp(start_us / 1e6, tz=timezone.utc).isoformat(),
        "home": to_jsonable(env.fleet.home),
        "signed": signed,
        "limits": to_jsonable(params.flight),
        "named_values": NAMED_VALUES,
        "episode": flown.episode,
        "messages": {
            "total": tracks.records,
            "by_type": tracks.messages,
            "by_system": {str(s): c for s, c in tracks.messages_by_system.items()},
        },
        "link_counts": flown.link_counts,
        "config": to_jsonable(config),
        "env": to_jsonable(env),
        "files": {
            "tlog": str(config.out),
            "summary": str(config.summary_path),
            "plans": [str(p) for p in plan_files],
        },
    }


def _write_plans(config: ExportConfig, env: EnvConfig, boundary_xy_m: NDArray, written: list[Path]) -> list[Path]:
    """Per UAV a .plan and a .waypoints file in config.plan_dir; boundary_xy_m (M, N + 1, 2) metres."""
    if config.plan_dir is None:
        return []
    files = []
    home = env.fleet.home
    limits = env.params.flight
    for i, xy in enumerate(boundary_xy_m):
        sysid = i + 1
        mission = build_mission(
            sysid,
            xy,
            altitude_m=limits.altitude_m,
            home=home,
            speed_mps=limits.speed_max_mps,
            region_size_m=limits.region_size_m,
        )
        for name, text in ((f"uav{sysid}.plan", plan_text(mission)), (f"uav{sysid}.waypoints", wpl_text(mission))):
            path = config.plan_dir / name
            write_bytes_atomic(path, text.encode())
            written.append(path)
            files.append(path)
    return files


# --------------------------------------------------------------------------------------------------
# The command line


def _integer_at_least(minimum: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} must be >= {minimum}")
        return value

    return parse


_count = _integer_at_least(1)
_seed = _integer_at_least(0)


def _home(text: str) -> GeoHome:
    try:
        return GeoHome.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    scenario = EnvConfig().params.scenario
    p = argparse.ArgumentParser(prog="python -m missions.export", description=__doc__.split("\n\n")[0])
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--checkpoint", type=Path, help="a trained checkpoint (rl.train's checkpoint.pt)")
    who.add_argument(
        "--policy",
        choices=[x.value for x in ExportPolicy if x is not ExportPolicy.CHECKPOINT],
        help="heuristic (centroid pilot), hover (UAVs hold their start) or random (uniform actions)",
    )
    p.add_argument(
        "--flight",
        choices=[f.value for f in FlightMode],
        default=FlightMode.RUCKIG.value,
        help="ruckig (the flight chain, default) or ideal (the paper's kinematics, stream synthesised)",
    )
    p.add_argument("--seed", type=_seed, default=0, help="episode seed (default 0)")
    p.add_argument("--ues", type=_count, help=f"number of UEs K (default {scenario.num_ues}, or the checkpoint's)")
    p.add_argument("--uavs", type=_count, help=f"number of UAVs M (default {scenario.num_uavs}, or the checkpoint's)")
    p.add_argument(
        "--slots", type=_count, help=f"slots N of the episode (default {scenario.num_slots}, or the checkpoint's)"
    )
    p.add_argument("--home", type=_home, help="LAT,LON,ALT of the region's origin (default ArduPilot SITL's CMAC)")
    p.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file (one passphrase line)")
    p.add_argument("--out", type=Path, required=True, help="the tlog to write")
    p.add_argument("--plan-dir", type=Path, help="folder for each UAV's .plan and .waypoints")
    p.add_argument("--summary", type=Path, help="the summary JSON (default: --out with .json)")
    return p


def config_from_args(args: argparse.Namespace) -> ExportConfig:
    return ExportConfig(
        out=args.out,
        policy=ExportPolicy.CHECKPOINT if args.checkpoint is not None else ExportPolicy(args.policy),
        checkpoint=args.checkpoint,
        flight=FlightMode(args.flight),
        seed=args.seed,
        num_ues=args.ues,
        num_uavs=args.uavs,
        num_slots=args.slots,
        home=args.home,
        plan_dir=args.plan_dir,
        summary=args.summary,
        signing_key_file=args.signing_key,
    )


def describe(result: ExportResult) -> str:
    """What an export wrote, for the terminal."""
    s = result.summary
    ep = s["episode"]
    counts = ", ".join(f"{kind} {n}" for kind, n in s["messages"]["by_type"].items())
    lines = [
        f"{result.tlog}: {s['messages']['total']} frames, {s['slots'] * s['slot_s']:.0f} s, {s['uavs']} UAVs "
        f"(sysids 1..{s['uavs']}), {s['ues']} UEs; {s['policy']} policy, {s['flight']} flight "
        f"({s['stream']['kind']}), seed {s['seed']}, {'signed' if s['signed'] else 'unsigned'}",
        f"  messages: {counts}",
        f"  episode: weighted energy {ep['weighted_energy_j']:.1f} J, deadline met {ep['deadline_met_wc']:.3f} "
        f"(worst case) / {ep['deadline_met_real']:.3f} (realised), collisions {ep['collisions']:.0f}, "
        f"region exits {ep['region_exits']:.0f}",
        f"  summary: {result.summary_path}",
    ]
    if result.plan_files:
        lines.append(f"  plans: {', '.join(str(p) for p in result.plan_files)}")
    lines.append(f"  exported in {s['wall_s']:.2f} s")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = config_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        result = export_mission(config)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(describe(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
