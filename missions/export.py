"""``python -m missions.export``: fly one episode and write it out for the tools of the field.

    python -m missions.export (--checkpoint PATH [--action sample|decision|mean]
                               | --policy heuristic|hover|random|greedy) [--flight ruckig|ideal]
        [--seed S] [--ues K] [--uavs M] [--slots N] [--config FILE] [--set PATH=VALUE ...]
        [--home LAT,LON,ALT] [--signing-key FILE] --out mission.tlog [--plan-dir DIR] [--summary mission.json]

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
of a tlog that is not there. Files already at those paths are refused before anything is flown, unless
``--force``.

What it wrote is validated with missions.validate's checks (``missions.validate.validate_tracks``, on the
limits the mission was flown under), and the summary's ``validation`` holds the outcome. A mission that fails
is removed and its violations listed, unless ``--allow-violations`` keeps it for study. An ``--flight ideal``
mission fails by construction (the paper's piecewise-constant acceleration jumps at every slot boundary,
beyond j_max), so it needs ``--allow-violations``.

Exit status (mec.cli): 0 when the mission was written and passes validation; 3 when it fails validation
(removed, or kept with ``--allow-violations``), with the violations listed on stderr; 2 for bad arguments
or inputs (an existing output without ``--force`` among them); 1 for any other failure, each with a one-line
message; 130 or 143 when interrupted (nothing is left written). The scenario flags are mec.cli's
(``--episode-length`` is an alias of ``--slots``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mec.cli import (
    EXIT_OK,
    Interrupted,
    add_config_arguments,
    add_progress_arguments,
    add_scenario_arguments,
    configured,
    run_cli,
)
from mec.config_io import to_jsonable, write_json_atomic
from mec.controllers import Controller
from mec.core import EnvConfig, MecCore
from mec.episode import SlotRecord, run_episode
from mec.episode_stats import SlotInfo
from mec.progress import Progress
from missions.ideal_stream import IdealStream
from missions.plans import build_mission, plan_text, wpl_text
from missions.policies import (
    CentroidHeuristicController,
    ExportPolicy,
    greedy_controller,
    hover_controller,
    random_controller,
)
from missions.tlog_tracks import TlogTracks, read_tracks
from missions.validate import MissionCheck, validate_tracks
from rl.policy_action import DEFAULT_ACTION, PolicyAction
from uavflight.atomic import write_bytes_atomic
from uavflight.checks import require_enum, require_int_at_least
from uavflight.fleet.config import FlightMode
from uavflight.frames import GeoHome
from uavflight.mavlink.tlog import TlogWriter

SUMMARY_FORMAT = "uavmec-mission-v1"
PROG = "python -m missions.export"
#: This CLI's own outcome (module docstring), apart from missions.validate's 1 and mec.cli's codes.
EXIT_VIOLATIONS = 3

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
    #: The environment a baseline policy flies (--config, --set); None: the defaults. A checkpoint flies its own.
    env: EnvConfig | None = None
    #: Replace files already at the paths it writes (else refused before anything is flown).
    force: bool = False
    #: Keep a mission that fails validation (else removed, MissionFailsValidation raised).
    allow_violations: bool = False
    #: How a checkpoint's policy acts (rl.policy_action): sampled as trained, from a stream seeded by seed.
    action: PolicyAction = DEFAULT_ACTION

    def __post_init__(self) -> None:
        require_enum(self, "policy", ExportPolicy)
        require_enum(self, "action", PolicyAction)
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
        if self.env is not None and (self.policy is ExportPolicy.CHECKPOINT or not isinstance(self.env, EnvConfig)):
            raise ValueError(
                f"ExportConfig.env = {self.env!r}: an EnvConfig for a baseline policy only (a checkpoint flies the "
                "environment it was trained in)"
            )
        if self.home is not None and not isinstance(self.home, GeoHome):
            raise ValueError(f"ExportConfig.home = {self.home!r}: must be a GeoHome or None")

    @property
    def summary_path(self) -> Path:
        return self.summary if self.summary is not None else self.out.with_suffix(".json")


@dataclass
class ExportResult:
    """What an export wrote: the summary (as written to its file), where, and its validation."""

    summary: dict[str, Any]
    tlog: Path
    summary_path: Path
    plan_files: list[Path] = field(default_factory=list)
    check: MissionCheck | None = None


class MissionFailsValidation(Exception):
    """The mission flown breaks the limits (missions.validate's checks); nothing of it was kept."""

    def __init__(self, check: MissionCheck) -> None:
        self.check = check
        super().__init__(
            f"{check.tracks.path}: the mission fails validation with {len(check.violations)} violation(s); "
            "nothing was written"
        )


def _validation(check: MissionCheck) -> dict[str, Any]:
    """The summary's "validation": what missions.validate would report, in the same terms."""
    report = check.to_dict()
    return {key: report[key] for key in ("ok", "violations", "checked", "extremes", "limits")}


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
        from rl.trainer import load_policy, policy_controller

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
        controller: Controller = policy_controller(ue, uav, config.action, env.partition, config.seed)
    else:
        env = config.env if config.env is not None else EnvConfig()
        controller = {
            ExportPolicy.HEURISTIC: CentroidHeuristicController,
            ExportPolicy.HOVER: hover_controller,
            ExportPolicy.RANDOM: lambda: random_controller(config.seed),
            ExportPolicy.GREEDY: greedy_controller,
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


def output_paths(config: ExportConfig, num_uavs: int) -> list[Path]:
    """Every file an export of num_uavs UAVs writes: the tlog, the summary, the plans."""
    paths = [config.out, config.summary_path]
    if config.plan_dir is not None:
        for sysid in range(1, num_uavs + 1):
            paths += [config.plan_dir / f"uav{sysid}.plan", config.plan_dir / f"uav{sysid}.waypoints"]
    return paths


def export_mission(config: ExportConfig, progress: Callable[[int], Progress] | None = None) -> ExportResult:
    """Fly one episode of world 0, write the tlog, validate it with missions.validate's checks, and write
    the plans and the summary (module docstring); progress, if given, makes the Progress that counts the
    slots flown from their number (known once the scenario is: a checkpoint's is its own).

    Raises ValueError (or OSError) for inputs that do not fit, and for files already at the paths it would
    write unless config.force; MissionFailsValidation when the mission breaks the limits, unless
    config.allow_violations (then the result's check lists them). On any failure no file is left behind.
    """
    started = time.perf_counter()
    env, controller = _scenario(config)
    signing = env.fleet.signing()  # reads the key file now: a bad one fails before anything is written
    existing = [p for p in output_paths(config, env.params.num_uavs) if p.exists()]
    if existing and not config.force:
        raise ValueError(
            f"{', '.join(map(str, existing))} already exist{'s' if len(existing) == 1 else ''}: "
            "pass --force to replace them, or choose another --out"
        )
    written: list[Path] = []
    recorder = TlogWriter(config.out)
    try:
        with contextlib.ExitStack() as stack:
            slots = None if progress is None else stack.enter_context(progress(env.params.scenario.num_slots))
            flown = _fly(env, controller, recorder, config.seed, slots)
        recorder.close()
        written.append(config.out)
        tracks = read_tracks(config.out, signing=signing)  # reads back what was written, checking signatures
        check = validate_tracks(tracks, env.params.flight)  # missions.validate's checks, on the limits flown
        if not check.ok and not config.allow_violations:
            raise MissionFailsValidation(check)
        plan_files = _write_plans(config, env, flown.boundary_xy_m, written)
        summary = _summary(config, env, flown, tracks, plan_files, signed=signing is not None)
        summary["validation"] = _validation(check)
        summary["wall_s"] = time.perf_counter() - started
        write_json_atomic(config.summary_path, summary)
        written.append(config.summary_path)
    except BaseException:
        recorder.abort()
        for path in written:
            path.unlink(missing_ok=True)
        raise
    return ExportResult(summary, config.out, config.summary_path, plan_files, check)


@dataclass(frozen=True)
class _Flown:
    """One exported episode: its summary, the reference at the slot boundaries (M, N + 1, 2) in metres,
    and the link counters ((M,) each; None in IDEAL mode)."""

    episode: dict[str, float]
    boundary_xy_m: NDArray[np.float64]
    link_counts: dict[str, list[int]] | None


def _fly(
    env: EnvConfig, controller: Controller, recorder: TlogWriter, seed: int, progress: Progress | None = None
) -> _Flown:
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
        boundary_xy: list[NDArray] = []

        def started() -> None:
            boundary_xy.append(core.fleet.true_xy_m()[0])
            if stream is not None:
                stream.reset(boundary_xy[0])

        def record(slot: SlotRecord) -> None:
            flight = slot.flight
            values = named_values(slot.result.info, slot.view.tasks.size_bits, m)
            if stream is None:
                core.fleet.send_named_values(values)
                boundary_xy.append(flight.reference.end_pos_xy_m.reshape(1, m, 2)[0])
            else:
                stream.fly_slot(slot.view.slot, flight)
                since_start_us = core.fleet.time_us() - env.fleet.start_time_us
                stream.send_named_values(since_start_us, {k: v[0] for k, v in values.items()})
                boundary_xy.append(flight.pos_xyz_m[0, :, :2])
            # Nothing later is stamped before the slot's end: write out what is older.
            recorder.flush_until(core.fleet.time_us())
            if progress is not None:
                progress.update(1)

        episode = run_episode(core, controller, seed, on_reset=started, on_slot=record)
        counts = None
        if ruckig:
            counts = {name: c[0].tolist() for name, c in core.fleet.link_counts().items()}
        return _Flown(episode.world(0), np.stack(boundary_xy, axis=1), counts)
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
        "action": config.action.value if config.policy is ExportPolicy.CHECKPOINT else None,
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


#: Where --set and --config reach in this CLI (mec.cli), for a baseline policy: the whole environment.
CONFIG_ROOT = "env"


def _home(text: str) -> GeoHome:
    try:
        return GeoHome.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--checkpoint", type=Path, help="a trained checkpoint (rl.train's checkpoint.pt)")
    who.add_argument(
        "--policy",
        choices=[x.value for x in ExportPolicy if x is not ExportPolicy.CHECKPOINT],
        help="heuristic (centroid pilot), hover (UAVs hold their start), random (uniform actions) or greedy "
        "(the paper's Greedy benchmark, mec.greedy)",
    )
    p.add_argument(
        "--flight",
        choices=[f.value for f in FlightMode],
        default=FlightMode.RUCKIG.value,
        help="ruckig (the flight chain, default) or ideal (the paper's kinematics, stream synthesised)",
    )
    p.add_argument(
        "--action",
        choices=[a.value for a in PolicyAction],
        help=f"how a checkpoint's policy acts (rl.policy_action; default {DEFAULT_ACTION.value}: sampled, as "
        "trained, from a stream seeded by --seed)",
    )
    add_scenario_arguments(p, note=", or the checkpoint's", seed_help="episode seed (>= 0; default 0)")
    add_config_arguments(p, root=CONFIG_ROOT)
    p.add_argument("--home", type=_home, help="LAT,LON,ALT of the region's origin (default ArduPilot SITL's CMAC)")
    p.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file (one passphrase line)")
    p.add_argument("--out", type=Path, required=True, help="the tlog to write")
    p.add_argument("--plan-dir", type=Path, help="folder for each UAV's .plan and .waypoints")
    p.add_argument("--summary", type=Path, help="the summary JSON (default: --out with .json)")
    p.add_argument("--force", action="store_true", help="replace files already at the paths it writes")
    p.add_argument(
        "--allow-violations",
        action="store_true",
        help=f"keep a mission that fails validation, for study (the exit status is still {EXIT_VIOLATIONS})",
    )
    add_progress_arguments(p)
    return p


def config_from_args(args: argparse.Namespace) -> ExportConfig:
    counts = {"num_ues": args.ues, "num_uavs": args.uavs, "num_slots": args.slots}
    env = None
    if args.config is not None or args.set:
        if args.checkpoint is not None:
            raise ValueError(
                "--config/--set apply to a baseline policy; a checkpoint flies the environment it was trained in"
            )
        # The file, then the scenario flags, then each --set, as in every CLI (mec.cli).
        env = configured(args, EnvConfig, EnvConfig(), root=CONFIG_ROOT)
        counts = dict.fromkeys(counts)
    if args.action is not None and args.checkpoint is None:
        raise ValueError("--action applies to a checkpoint's policy; a baseline policy acts its own way")
    return ExportConfig(
        env=env,
        out=args.out,
        policy=ExportPolicy.CHECKPOINT if args.checkpoint is not None else ExportPolicy(args.policy),
        checkpoint=args.checkpoint,
        flight=FlightMode(args.flight),
        seed=args.seed,
        **counts,
        home=args.home,
        plan_dir=args.plan_dir,
        summary=args.summary,
        signing_key_file=args.signing_key,
        force=args.force,
        allow_violations=args.allow_violations,
        action=DEFAULT_ACTION if args.action is None else PolicyAction(args.action),
    )


def describe(result: ExportResult) -> str:
    """What an export wrote, for the terminal."""
    s = result.summary
    ep = s["episode"]
    counts = ", ".join(f"{kind} {n}" for kind, n in s["messages"]["by_type"].items())
    lines = [
        f"{result.tlog}: {s['messages']['total']} frames, {s['slots'] * s['slot_s']:.0f} s, {s['uavs']} UAVs "
        f"(sysids 1..{s['uavs']}), {s['ues']} UEs; {s['policy']} policy"
        + (f" (--action {s['action']})" if s.get("action") else "")
        + f", {s['flight']} flight "
        f"({s['stream']['kind']}), seed {s['seed']}, {'signed' if s['signed'] else 'unsigned'}",
        f"  messages: {counts}",
        f"  episode: weighted energy {ep['weighted_energy_j']:.1f} J, deadline met {ep['deadline_met_wc']:.3f} "
        f"(worst case) / {ep['deadline_met_real']:.3f} (realised), collisions {ep['collisions']:.0f}, "
        f"region exits {ep['region_exits']:.0f}, separation interventions {ep['separation_interventions']:.0f}",
        f"  summary: {result.summary_path}",
    ]
    if result.plan_files:
        lines.append(f"  plans: {', '.join(str(p) for p in result.plan_files)}")
    validation = s.get("validation")
    if validation is not None:
        checked = ", ".join(validation["checked"])
        lines.append(
            f"  validated (missions.validate's checks: {checked}): "
            + ("ok" if validation["ok"] else f"{len(validation['violations'])} violation(s), kept (--allow-violations)")
        )
    lines.append(f"  exported in {s['wall_s']:.2f} s")
    return "\n".join(lines)


def _violations(check: MissionCheck) -> str:
    return "\n".join(f"  {v.describe()}" for v in check.violations)


def _starting(config: ExportConfig, slots: int) -> str:
    """Where the export goes, said before it flies."""
    source = f"checkpoint {config.checkpoint}" if config.checkpoint is not None else f"{config.policy.value} policy"
    extra = [str(config.summary_path)] + ([f"plans in {config.plan_dir}"] if config.plan_dir is not None else [])
    return (
        f"{PROG}: flying one episode of {slots} slots ({source}, {config.flight.value} flight, seed {config.seed}) "
        f"into {config.out}, {', '.join(extra)}; then missions.validate's checks"
    )


def _run(args: argparse.Namespace) -> int:
    config = config_from_args(args)

    def progress(slots: int) -> Progress:
        # Called once the inputs have been read and the outputs found free: a bad one gets its error alone.
        print(_starting(config, slots), file=sys.stderr, flush=True)
        return Progress(slots, unit="slots", desc="export", enabled=not args.no_progress, log_every_s=args.log_every)

    try:
        result = export_mission(config, progress)
    except MissionFailsValidation as exc:
        print(
            f"{PROG}: {exc}; --allow-violations keeps such a mission for study:\n{_violations(exc.check)}",
            file=sys.stderr,
        )
        return EXIT_VIOLATIONS
    except KeyboardInterrupt as exc:
        raise Interrupted.of(exc, "the export was stopped; what it had written is removed") from None
    print(describe(result))
    if result.check is not None and not result.check.ok:
        print(f"{PROG}: the mission fails validation; kept as asked:\n{_violations(result.check)}", file=sys.stderr)
        return EXIT_VIOLATIONS
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
