"""``python -m missions.validate mission.tlog [--json]``: check a flight in a tlog against the kinematic limits.

The tlog is read with pymavlink; each UAV's reference is rebuilt from the setpoints it was sent and its
flown trajectory from the LOCAL_POSITION_NED telemetry it sent (``missions.tlog_tracks``), and the
``uavflight.guidance.limits`` validator runs on them:

    reference (setpoints)   speed <= v_max and acceleration <= a_max from the setpoints' own velocity
                            and acceleration fields (positions are differenced only where a type mask
                            ignores them), jerk <= j_max from differences of successive accelerations;
    flown (telemetry)       inside the region [0, X]^2 and at the altitude H within its tolerance, per
                            UAV; separation >= d_min between every pair, at the instants all UAVs report.

Every limit carries a relative slack of 1e-5 (``WIRE_SLACK``): the fields travel as float32, whose
rounding (6e-8 relative) turns a jerk exactly at j_max, as ruckig plans it, into a difference a few
1e-6 above it. The flown checks read noisy fixes, which is why the altitude has its tolerance.

The limits are ``KinematicLimits()`` (the paper's scenario) unless ``--limits FILE`` gives a JSON object
of KinematicLimits fields (or an export summary, whose "limits" it reads); ``--v-max`` and the other
options override single fields. ``--signing-key FILE`` also checks every frame's MAVLink 2 signature.

Exit status: 0 when every check holds; 1 with the list of violations; 2 when the file cannot be read
(missing, not a tlog, truncated, corrupt, a failed signature) or holds nothing to validate, with a
message that says which (mec.cli's one mapping, which also gives 1 for an unexpected failure, its one-line
message on stderr and no JSON). ``--json`` prints one object: ok, file, uavs, messages (per type), violations
(each with sysid, time_s since the log's first record, time_unix_us, quantity, value, limit, and
other_sysid for a separation), and the checks, extremes and limits used.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mec.cli import EXIT_BAD_INPUT, EXIT_OK, run_cli
from mec.config_io import from_jsonable, read_json_file, to_jsonable
from missions.tlog_tracks import TlogTracks, read_tracks
from uavflight.frames import ned_to_xyz
from uavflight.guidance.limits import REFERENCE_CHECKS, KinematicLimits, Quantity, ValidationReport, validate_trajectory
from uavflight.mavlink.signing import SigningConfig

#: Relative slack on every limit for the float32 rounding of the wire (module docstring).
WIRE_SLACK = 1e-5
_PER_UAV_FLOWN = frozenset({Quantity.REGION, Quantity.ALTITUDE})
_PAIR_FLOWN = frozenset({Quantity.SEPARATION})

EXIT_VIOLATIONS = 1  # this CLI's own outcome, beside mec.cli's EXIT_OK and EXIT_BAD_INPUT
EXIT_UNREADABLE = EXIT_BAD_INPUT


@dataclass(frozen=True)
class MissionViolation:
    """One violation, in the tlog's terms: the UAV's sysid and the time of the worst sample."""

    sysid: int
    time_s: float  # since the log's first record
    time_unix_us: int
    quantity: Quantity
    value: float
    limit: float
    other_sysid: int | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "sysid": self.sysid,
            "time_s": self.time_s,
            "time_unix_us": self.time_unix_us,
            "quantity": self.quantity.value,
            "value": self.value,
            "limit": self.limit,
        }
        if self.other_sysid is not None:
            out["other_sysid"] = self.other_sysid
        return out

    def describe(self) -> str:
        lower = self.quantity is Quantity.SEPARATION
        who = f"UAVs {self.sysid} and {self.other_sysid}" if lower else f"UAV {self.sysid}"
        return (
            f"t = {self.time_s:.3f} s, {who}: {self.quantity.value} {self.value:.6g} "
            f"{'<' if lower else '>'} limit {self.limit:.6g}"
        )


@dataclass(frozen=True)
class MissionCheck:
    """The outcome of validating one tlog."""

    tracks: TlogTracks
    limits: KinematicLimits
    report: ValidationReport
    violations: tuple[MissionViolation, ...]

    @property
    def ok(self) -> bool:
        return not self.violations

    def to_dict(self) -> dict[str, Any]:
        t = self.tracks
        return {
            "ok": self.ok,
            "file": str(t.path),
            "uavs": t.sysids,
            "messages": t.messages,
            "records": t.records,
            "duration_s": (t.end_time_us - t.start_time_us) / 1e6,
            "start_time_unix_us": t.start_time_us,
            "violations": [v.to_dict() for v in self.violations],
            "checked": sorted(q.value for q in self.report.checked),
            "extremes": {
                q.value: value for q, value in sorted(self.report.extremes.items(), key=lambda kv: kv[0].value)
            },
            "limits": to_jsonable(self.limits),
        }

    def summary(self) -> str:
        t = self.tracks
        head = (
            f"{t.path}: {t.records} frames over {(t.end_time_us - t.start_time_us) / 1e6:.1f} s, "
            f"UAVs {', '.join(str(s) for s in t.sysids)}"
        )
        counts = ", ".join(f"{kind} {n}" for kind, n in t.messages.items())
        ext = self.report.extremes
        figures = ", ".join(
            f"{q.value} {'min' if q is Quantity.SEPARATION else 'max'} {ext[q]:.4g}"
            for q in sorted(self.report.checked, key=lambda q: q.value)
        )
        if self.ok:
            return f"{head}\n  messages: {counts}\n  ok: {figures}"
        lines = [head, f"  messages: {counts}", f"  {len(self.violations)} violation(s):"]
        lines += [f"    {v.describe()}" for v in self.violations]
        return "\n".join(lines)


def validate_tracks(tracks: TlogTracks, limits: KinematicLimits | None = None) -> MissionCheck:
    """Run the reference and flown checks of the module docstring on a tlog's tracks (limits None:
    ``KinematicLimits()``, the paper's scenario).

    ValueError when there is nothing to validate (no setpoints and no fixes), or when two or more UAVs
    report fixes but never at the same instant (their separation cannot be checked).
    """
    limits = KinematicLimits() if limits is None else limits
    if not tracks.setpoints and not tracks.fixes:
        raise ValueError(
            f"{tracks.path}: no SET_POSITION_TARGET_LOCAL_NED and no LOCAL_POSITION_NED in its "
            f"{tracks.records} frames: nothing to validate"
        )
    report = ValidationReport(frozenset())
    for sysid, sp in tracks.setpoints.items():
        report = report.merged(
            validate_trajectory(
                tracks.seconds(sp.times_us),
                ned_to_xyz(sp.pos_ned_m)[:, None, :],
                limits,
                vel_xyz_mps=ned_to_xyz(sp.vel_ned_mps)[:, None, :] if sp.velocity_used else None,
                accel_xyz_mps2=ned_to_xyz(sp.acc_ned_mps2)[:, None, :] if sp.acceleration_used else None,
                checks=REFERENCE_CHECKS,
                rel_slack=WIRE_SLACK,
                uav_ids=[sysid],
            )
        )
    for sysid, fix in tracks.fixes.items():
        report = report.merged(
            validate_trajectory(
                tracks.seconds(fix.times_us),
                ned_to_xyz(fix.pos_ned_m)[:, None, :],
                limits,
                checks=_PER_UAV_FLOWN,
                rel_slack=WIRE_SLACK,
                uav_ids=[sysid],
            )
        )
    if len(tracks.fixes) > 1:
        report = report.merged(_separation(tracks, limits))
    return MissionCheck(tracks, limits, report, tuple(_in_tlog_terms(tracks, report)))


def _separation(tracks: TlogTracks, limits: KinematicLimits) -> ValidationReport:
    """The separation check on the instants at which every UAV reported a fix."""
    fixes = list(tracks.fixes.values())
    common = fixes[0].times_us
    for fix in fixes[1:]:
        common = np.intersect1d(common, fix.times_us, assume_unique=True)
    if common.size == 0:
        raise ValueError(
            f"{tracks.path}: UAVs {', '.join(str(f.sysid) for f in fixes)} never report a LOCAL_POSITION_NED "
            "at the same instant: their separation cannot be checked"
        )
    pos = np.stack([ned_to_xyz(f.pos_ned_m[np.searchsorted(f.times_us, common)]) for f in fixes], axis=1)
    return validate_trajectory(
        tracks.seconds(common),
        pos,
        limits,
        checks=_PAIR_FLOWN,
        rel_slack=WIRE_SLACK,
        uav_ids=[f.sysid for f in fixes],
    )


def _in_tlog_terms(tracks: TlogTracks, report: ValidationReport) -> list[MissionViolation]:
    return [
        MissionViolation(
            sysid=v.uav,
            time_s=v.time_s,
            time_unix_us=tracks.start_time_us + round(v.time_s * 1e6),
            quantity=v.quantity,
            value=v.value,
            limit=v.limit,
            other_sysid=v.other_uav,
        )
        for v in report.violations
    ]


def validate_tlog(
    path: str | Path, limits: KinematicLimits | None = None, *, signing: SigningConfig | None = None
) -> MissionCheck:
    """Read and validate a tlog (ValueError or OSError when it cannot be read or validated); limits as in
    validate_tracks."""
    return validate_tracks(read_tracks(path, signing=signing), limits)


# --------------------------------------------------------------------------------------------------
# The command line

#: option -> (KinematicLimits field, what it is); the help shows the field's default
_LIMIT_OPTIONS = {
    "v_max": ("speed_max_mps", "speed limit v_max, m/s"),
    "a_max": ("accel_max_mps2", "acceleration limit a_max, m/s^2"),
    "j_max": ("jerk_max_mps3", "jerk limit j_max, m/s^3"),
    "d_min": ("separation_min_m", "separation d_min, m"),
    "region": ("region_size_m", "side X of the square region [0, X]^2, m"),
    "altitude": ("altitude_m", "flight altitude H above home, m"),
    "altitude_tol": ("altitude_tolerance_m", "altitude tolerance, m"),
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m missions.validate", description=__doc__.split("\n\n")[0])
    p.add_argument("tlog", type=Path, help="the tlog to check")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--limits", type=Path, help="JSON of KinematicLimits fields, or an export summary (its 'limits')")
    default = KinematicLimits()
    for option, (field, what) in _LIMIT_OPTIONS.items():
        value = getattr(default, field)
        p.add_argument(f"--{option.replace('_', '-')}", type=float, help=f"{what} (default {value:g})")
    p.add_argument("--signing-key", type=Path, help="check every frame's MAVLink 2 signature with this key file")
    return p


def limits_from_args(args: argparse.Namespace) -> KinematicLimits:
    """The limits the options describe (ValueError naming the field or file that does not fit)."""
    limits = KinematicLimits()
    if args.limits is not None:
        data = read_json_file(args.limits, "--limits")
        if isinstance(data, dict) and isinstance(data.get("limits"), dict):
            data = data["limits"]
        limits = from_jsonable(KinematicLimits, data, f"--limits {args.limits}")
    changes = {
        field: getattr(args, option)
        for option, (field, _) in _LIMIT_OPTIONS.items()
        if getattr(args, option) is not None
    }
    return dataclasses.replace(limits, **changes) if changes else limits


def _run(args: argparse.Namespace) -> int:
    limits = limits_from_args(args)
    signing = None if args.signing_key is None else SigningConfig.from_key_file(args.signing_key)
    try:
        check = validate_tlog(args.tlog, limits, signing=signing)
    except (ValueError, OSError) as exc:
        message = str(exc) if isinstance(exc, ValueError) else f"{args.tlog}: cannot read it ({exc.strerror})"
        if args.json:  # a reader of --json output gets the failure there too, not only on stderr
            print(json.dumps({"ok": False, "file": str(args.tlog), "error": message}))
        raise ValueError(message) from None  # run_cli: on stderr, exit EXIT_UNREADABLE
    print(json.dumps(check.to_dict(), indent=2) if args.json else check.summary())
    return EXIT_OK if check.ok else EXIT_VIOLATIONS


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
