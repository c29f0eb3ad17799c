"""python -m mec.inspect (the CLI: its main(argv) in-process, and once through subprocess), and what it runs:
the scenario and the heuristic."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mec import inspect
from mec.channel import draw_channel_state
from mec.computing import uav_frequencies_hz
from mec.heuristic import heuristic_decisions, nearest_uav
from mec.inspect import run_inspection
from mec.outcome import worst_case_rates
from mec.params import SystemParams
from mec.partition import optimal_partition
from mec.scenario import MAX_PLACEMENT_TRIES, draw_positions, min_pair_distance_m
from mec.tasks import draw_tasks

KEYS = {
    "sinr_wc_db",
    "sinr_real_db",
    "rate_wc_mbps",
    "rate_real_mbps",
    "deadline_met_wc",
    "deadline_met_real",
}


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mec.inspect", *args], capture_output=True, text=True, timeout=120, check=False
    )


def _small(k: int = 5, m: int = 2, slots: int = 200) -> SystemParams:
    p = SystemParams()
    return dataclasses.replace(
        p, scenario=dataclasses.replace(p.scenario, num_ues=k, num_uavs=m, num_slots=slots)
    )


def test_cli_json_figures(run_main) -> None:
    done = run_main(inspect.main, "--json", "--seed", "1", "--ues", "5", "--uavs", "2")
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    assert set(figures) == KEYS | {"energy_j"}
    for key in ("sinr_wc_db", "sinr_real_db", "rate_wc_mbps", "rate_real_mbps"):
        p = figures[key]
        assert set(p) == {"p10", "p50", "p90"}
        assert p["p10"] <= p["p50"] <= p["p90"]
    assert figures["rate_wc_mbps"]["p50"] <= figures["rate_real_mbps"]["p50"]
    for key in ("deadline_met_wc", "deadline_met_real"):
        assert 0.0 <= figures[key] <= 1.0
    assert figures["deadline_met_wc"] <= figures["deadline_met_real"]
    assert set(figures["energy_j"]) == {"ue_local", "ue_offload", "uav_compute", "uav_fly"}
    assert all(v > 0 for v in figures["energy_j"].values())
    # Hovering: P(0) = 138.1 W for 2 UAVs over 200 one-second slots.
    assert figures["energy_j"]["uav_fly"] == pytest.approx(2 * 200 * 138.1, rel=1e-12)
    # The CLI prints what the function returns.
    assert figures == json.loads(json.dumps(run_inspection(_small(), 1)))


def test_same_seed_same_output_other_seed_other_output(run_main) -> None:
    first = run_main(inspect.main, "--json", "--seed", "3", "--ues", "4", "--uavs", "2", "--slots", "20")
    second = run_main(inspect.main, "--json", "--seed", "3", "--ues", "4", "--uavs", "2", "--slots", "20")
    other = run_main(inspect.main, "--json", "--seed", "4", "--ues", "4", "--uavs", "2", "--slots", "20")
    assert first.returncode == second.returncode == other.returncode == 0
    assert first.stdout == second.stdout
    assert first.stdout != other.stdout


def test_cli_table(run_main) -> None:
    done = run_main(inspect.main, "--seed", "2", "--ues", "3", "--uavs", "1", "--slots", "5")
    assert done.returncode == 0, done.stderr
    assert "SINR worst case (dB)" in done.stdout and "deadline met, realised" in done.stdout


@pytest.mark.slow
def test_python_m_mec_inspect_prints_what_main_prints(run_main) -> None:
    args = ("--json", "--seed", "3", "--ues", "4", "--uavs", "2", "--slots", "20")
    done = _cli(*args)
    assert done.returncode == 0, done.stderr
    assert done.stdout == run_main(inspect.main, *args).stdout
    assert _cli("--ues", "0").returncode == 2


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (("--ues", "0"), "--ues"),
        (("--uavs", "0"), "--uavs"),
        (("--slots", "0"), "--slots"),
        (("--seed", "-1"), "--seed"),
        (("--ues", "many"), "--ues"),
        (("--uavs", "2000"), "num_uavs"),  # 2000 UAVs 50 m apart do not fit in 1 km^2
    ],
)
def test_bad_arguments_exit_2_naming_them(args: tuple[str, ...], named: str, run_main) -> None:
    done = run_main(inspect.main, "--json", *args)
    assert done.returncode == 2
    assert named in done.stderr


def test_run_inspection_refuses_a_bad_seed() -> None:
    with pytest.raises(ValueError, match="seed"):
        run_inspection(_small(slots=1), -1)


# --- the scenario --------------------------------------------------------------------------------


@given(st.integers(1, 12), st.integers(0, 10_000))
def test_positions_lie_in_the_region_and_keep_the_separation(m: int, seed: int) -> None:
    params = _small(k=7, m=m)
    ue, uav = draw_positions(np.random.default_rng(seed), 5, params)
    assert ue.shape == (5, 7, 2) and uav.shape == (5, m, 2)
    assert ue.min() >= 0 and ue.max() <= 1000 and uav.min() >= 0 and uav.max() <= 1000
    assert np.all(min_pair_distance_m(uav) >= 50.0)


def test_positions_are_uniform_and_seeded() -> None:
    ue, uav = draw_positions(np.random.default_rng(0), 400, SystemParams())
    assert abs(ue.mean() - 500.0) < 10.0 and abs(uav.mean() - 500.0) < 15.0
    assert abs(ue.std() - 1000.0 / np.sqrt(12.0)) < 5.0
    again = draw_positions(np.random.default_rng(0), 400, SystemParams())
    np.testing.assert_array_equal(again[1], uav)


def test_min_pair_distance_by_hand() -> None:
    xy = np.array([[[0.0, 0.0], [3.0, 4.0], [10.0, 0.0]], [[0.0, 0.0], [0.0, 1.0], [9.0, 9.0]]])
    np.testing.assert_allclose(min_pair_distance_m(xy), [5.0, 1.0])
    assert min_pair_distance_m(np.zeros((2, 1, 2)))[0] == np.inf


def test_impossible_placements_are_refused() -> None:
    p = _small(m=500)
    crowded = dataclasses.replace(p, flight=dataclasses.replace(p.flight, separation_min_m=100.0))
    with pytest.raises(ValueError, match="num_uavs = 500"):
        draw_positions(np.random.default_rng(0), 1, crowded)
    # 30 UAVs 200 m apart pass the area bound but a uniform draw never finds such a packing.
    q = _small(m=30)
    tight = dataclasses.replace(q, flight=dataclasses.replace(q.flight, separation_min_m=200.0))
    with pytest.raises(ValueError, match=f"{MAX_PLACEMENT_TRIES} tries"):
        draw_positions(np.random.default_rng(0), 2, tight)
    with pytest.raises(ValueError, match="batch"):
        draw_positions(np.random.default_rng(0), 0, SystemParams())


# --- the heuristic -------------------------------------------------------------------------------


def test_nearest_uav_by_hand() -> None:
    ue = np.array([[[0.0, 0.0], [900.0, 900.0], [500.0, 499.0], [500.0, 500.0]]])
    uav = np.array([[[100.0, 100.0], [800.0, 800.0], [500.0, 300.0]]])
    np.testing.assert_array_equal(nearest_uav(ue, uav), [[0, 1, 2, 2]])
    tie = np.array([[[0.0, 0.0]]])
    np.testing.assert_array_equal(nearest_uav(tie, np.array([[[1.0, 0.0], [-1.0, 0.0]]])), [[0]])


def test_heuristic_decisions() -> None:
    params = _small(k=9, m=3)
    rng = np.random.default_rng(7)
    ue, uav = draw_positions(rng, 4, params)
    tasks = draw_tasks(rng, 4, params)
    channel = draw_channel_state(params, ue, uav, uav, rng)
    est = uav + 5.0  # the heuristic associates by the estimate it is given
    d = heuristic_decisions(params, ue, est, channel, tasks)
    np.testing.assert_array_equal(d.association, nearest_uav(ue, est))
    np.testing.assert_array_equal(d.uav_cpu_share, np.ones((4, 3)))
    f_u = uav_frequencies_hz(d.association, d.uav_cpu_share, d.uav_cpu_split, params)
    for b in range(4):
        for m in range(3):
            served = d.association[b] == m
            np.testing.assert_allclose(f_u[b, served], 1e10 / max(served.sum(), 1))
    everyone = np.ones((4, 9), dtype=bool)
    rates = worst_case_rates(params, channel, d.association, everyone)
    rho, _ = optimal_partition(tasks.size_bits, tasks.complexity_wc_cpb, rates, f_u, params)
    np.testing.assert_array_equal(d.rho, rho)
