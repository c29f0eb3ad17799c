"""The regime the parameters give: one episode of the heuristic with the UAVs hovering at their starts.

    python -m mec.inspect [--seed S] [--ues K] [--uavs M] [--slots N] [--config FILE] [--set PATH=VALUE]
                          [--json]

The scenario flags, --config and --set are those of mec.cli; they reach env.params (the system parameters).

Each slot draws new tasks and channels (the UAV positions are known exactly, so the CSI error is only
the drawn one), the heuristic of mec.heuristic decides, and mec.outcome evaluates. Printed: worst-case
and realised SINR (dB) and rate (Mbit/s) at the associated UAV as p10 / p50 / p90 over all UE-slots
(a UE that computes locally still has the SINR it would get against this slot's transmitters), the
share of UE-slots meeting the deadline in the worst case and as realised, and the episode's energy
split (J, realised basis; the hover energy is P(0) * slot per UAV and slot, uavflight.energy).

SINR percentiles are taken on the linear values and then given in dB; a worst-case SINR of 0 is
-inf dB, which JSON writes as null (as it does any non-finite number).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from mec.channel import draw_channel_state
from mec.cli import add_config_arguments, add_scenario_arguments, configured, run_cli
from mec.heuristic import heuristic_decisions
from mec.outcome import evaluate_slot
from mec.params import SystemParams
from mec.scenario import draw_positions
from mec.tasks import draw_tasks
from uavflight.energy import propulsion_power_w

PERCENTILES = (10, 50, 90)


def _percentiles(values: np.ndarray, scale: float = 1.0) -> dict[str, float]:
    p = np.percentile(values, PERCENTILES)
    return {f"p{q}": float(v) * scale for q, v in zip(PERCENTILES, p, strict=True)}


def _percentiles_db(values: np.ndarray) -> dict[str, float]:
    p = np.percentile(values, PERCENTILES)
    return {
        f"p{q}": (10.0 * math.log10(v) if v > 0 else -math.inf) for q, v in zip(PERCENTILES, p, strict=True)
    }


def run_inspection(params: SystemParams, seed: int) -> dict[str, Any]:
    """One episode (params.scenario.num_slots slots, one world) of the heuristic, UAVs hovering.

    Returns the figures as a dict: sinr_wc_db, sinr_real_db, rate_wc_mbps, rate_real_mbps (each
    {p10, p50, p90}), deadline_met_wc, deadline_met_real (shares in [0, 1]) and energy_j ({ue_local,
    ue_offload, uav_compute, uav_fly}, joules over the episode). Same params and seed, same numbers.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
    rng = np.random.default_rng(seed)
    ue_xy_m, uav_xy_m = draw_positions(rng, 1, params)
    slots = params.scenario.num_slots
    hover_j = float(propulsion_power_w(0.0, params.power)) * params.scenario.slot_s
    sinr_wc, sinr_real, rate_wc, rate_real, met_wc, met_real = [], [], [], [], [], []
    energy = {"ue_local": 0.0, "ue_offload": 0.0, "uav_compute": 0.0, "uav_fly": 0.0}
    for _ in range(slots):
        tasks = draw_tasks(rng, 1, params)
        channel = draw_channel_state(params, ue_xy_m, uav_xy_m, uav_xy_m, rng)
        decisions = heuristic_decisions(params, ue_xy_m, uav_xy_m, channel, tasks)
        out = evaluate_slot(params, ue_xy_m, channel, tasks, decisions)
        sinr_wc.append(out.sinr_wc.ravel())
        sinr_real.append(out.sinr_real.ravel())
        rate_wc.append(out.rate_wc_bps.ravel())
        rate_real.append(out.rate_real_bps.ravel())
        met_wc.append(out.deadline_met_wc.ravel())
        met_real.append(out.deadline_met_real.ravel())
        energy["ue_local"] += float(out.energy_local_j.sum())
        energy["ue_offload"] += float(out.energy_offload_j.sum())
        energy["uav_compute"] += float(out.energy_uav_compute_j.sum())
        energy["uav_fly"] += hover_j * params.num_uavs
    return {
        "sinr_wc_db": _percentiles_db(np.concatenate(sinr_wc)),
        "sinr_real_db": _percentiles_db(np.concatenate(sinr_real)),
        "rate_wc_mbps": _percentiles(np.concatenate(rate_wc), 1e-6),
        "rate_real_mbps": _percentiles(np.concatenate(rate_real), 1e-6),
        "deadline_met_wc": float(np.concatenate(met_wc).mean()),
        "deadline_met_real": float(np.concatenate(met_real).mean()),
        "energy_j": energy,
    }


def _finite_or_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _format(figures: dict[str, Any], params: SystemParams, seed: int) -> str:
    k, m, n = params.num_ues, params.num_uavs, params.scenario.num_slots
    lines = [f"mec.inspect: seed {seed}, K = {k} UEs, M = {m} UAVs hovering, N = {n} slots (heuristic)"]
    for key, label in (
        ("sinr_wc_db", "SINR worst case (dB)"),
        ("sinr_real_db", "SINR realised   (dB)"),
        ("rate_wc_mbps", "rate worst case (Mbit/s)"),
        ("rate_real_mbps", "rate realised   (Mbit/s)"),
    ):
        p = figures[key]
        lines.append(f"  {label:<26} p10 {p['p10']:8.2f}  p50 {p['p50']:8.2f}  p90 {p['p90']:8.2f}")
    lines.append(f"  deadline met, worst case   {figures['deadline_met_wc']:.3f} of UE-slots")
    lines.append(f"  deadline met, realised     {figures['deadline_met_real']:.3f} of UE-slots")
    e = figures["energy_j"]
    lines.append(
        f"  episode energy (J)         ue_local {e['ue_local']:.1f}  ue_offload {e['ue_offload']:.1f}  "
        f"uav_compute {e['uav_compute']:.1f}  uav_fly {e['uav_fly']:.1f}"
    )
    return "\n".join(lines)


#: Where --set and --config reach in this CLI (mec.cli): the system parameters only; the UAVs hover.
CONFIG_ROOT = "env.params"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m mec.inspect", description=__doc__.split("\n")[0])
    add_scenario_arguments(parser)
    add_config_arguments(parser, root=CONFIG_ROOT)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    return parser


def params_from_args(args: argparse.Namespace) -> SystemParams:
    """The system parameters the arguments describe (ValueError naming the flag or file that does not fit)."""
    return configured(args, SystemParams, SystemParams(), root=CONFIG_ROOT)


def _run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    figures = run_inspection(params, args.seed)  # a ValueError when, e.g., the region holds fewer UAVs
    if args.json:
        print(json.dumps(_finite_or_none(figures), allow_nan=False))
    else:
        print(_format(figures, params, args.seed))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    sys.exit(main())
