"""The compiled vehicle kernel (uavflight.vehicle.kernel) against the numpy model it compiles, kept as its
reference (``VehicleKernel.NUMPY``): random flights with events inside the calls, whole RUCKIG episodes in
gusts, the setpoint timeout, the battery, and the cache that makes it compile once per machine."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mec.core import EnvConfig, MecCore
from mec.params import ScenarioParams, SystemParams
from rl.bench import _random_commands
from uavflight.energy import RotorcraftPowerParams, propulsion_energy_j, propulsion_power_w
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.fleet import Fleet
from uavflight.streams import world_seed_sequences
from uavflight.vehicle.battery import BatteryParams
from uavflight.vehicle.controller import ReferencePhase
from uavflight.vehicle.dynamics import FlightRecord, MultirotorBatch
from uavflight.vehicle.params import MultirotorParams, PositionControllerParams, VehicleKernel
from uavflight.vehicle.wind import WindModel, WindParams

ROOT = Path(__file__).resolve().parents[1]
GUSTS = WindParams(model=WindModel.MEAN_AND_GUSTS, mean_north_mps=3.0, mean_east_mps=-2.0)
# The two kernels differ in rounding only (the controller's linear part summed term by term rather than by
# a matrix product): measured 1.1e-13 m over these flights. 1e-6 m is what they are held to.
TOLERANCE_M = 1e-6


def _pair(n: int, **kwargs: object) -> dict[VehicleKernel, MultirotorBatch]:
    return {kernel: MultirotorBatch(n, kernel=kernel, **kwargs) for kernel in VehicleKernel}


def _assert_same_state(numpy_batch: MultirotorBatch, numba_batch: MultirotorBatch, atol: float) -> None:
    np.testing.assert_allclose(numba_batch._state, numpy_batch._state, rtol=0.0, atol=atol)
    np.testing.assert_allclose(numba_batch._actuator_step, numpy_batch._actuator_step, rtol=0.0, atol=atol)
    np.testing.assert_array_equal(numba_batch.reference_phase, numpy_batch.reference_phase)
    np.testing.assert_array_equal(numba_batch.guided._event_step, numpy_batch.guided._event_step)
    assert numba_batch.guided.next_event_step == numpy_batch.guided.next_event_step
    np.testing.assert_array_equal(numba_batch.wind.wind_ned_mps, numpy_batch.wind.wind_ned_mps)
    assert numba_batch.step_index == numpy_batch.step_index


def test_random_flights_agree_with_the_numpy_model_through_timeouts_gusts_and_limits() -> None:
    """Two worlds of three vehicles in gusts, random setpoints (some beyond the tilt and thrust limits) to
    random vehicles, advanced by random numbers of steps (0 to 40: the events fall inside the calls), with
    silences longer than the timeout: the kernel's state, events, record and battery are the model's."""
    seeds = list(world_seed_sequences(11, 2))
    # A vertical integrator too, so that the thrust floor's anti-windup is exercised.
    params = MultirotorParams(controller=PositionControllerParams(vel_i_z=0.5))
    batches = _pair(6, params=params, wind=GUSTS, seed=seeds, battery=BatteryParams())
    records = {k: FlightRecord(6, 2000) for k in batches}
    rng = np.random.default_rng(5)
    start = np.column_stack((rng.uniform(0, 900, (6, 2)), np.full(6, -200.0)))
    for kernel, batch in batches.items():
        batch.reset(start)
        batch.record_state(records[kernel])
    phases_seen: set[int] = set()
    pos, vel = start.copy(), np.zeros((6, 3))
    for n in range(260):
        acc = np.zeros((6, 3))
        acc[:, :2] = rng.uniform(-6.0, 6.0, (6, 2))
        acc[:, 2] = rng.uniform(-15.0, 15.0, 6) * (rng.uniform(size=6) < 0.1)  # now and then past the thrust range
        silent = 80 <= n < 140 or 170 <= n < 200  # long enough to time out, brake and hold
        mask = (rng.uniform(size=6) < 0.8) & (not silent)
        steps = int(rng.integers(0, 41))
        for kernel, batch in batches.items():
            batch.set_setpoints(mask, pos, vel, acc)
            if records[kernel].num_samples + steps > records[kernel].capacity_steps:
                records[kernel].clear()
                batch.record_state(records[kernel])
            batch.advance(steps, records[kernel])
        vel = np.clip(vel + acc * 0.1, -12.0, 12.0)
        pos = pos + vel * 0.1
        reference, compiled = batches[VehicleKernel.NUMPY], batches[VehicleKernel.NUMBA]
        _assert_same_state(reference, compiled, TOLERANCE_M)
        phases_seen.update(compiled.reference_phase.tolist())
    assert phases_seen == {int(p) for p in ReferencePhase}  # tracking, braking and holding all flown
    reference, compiled = records[VehicleKernel.NUMPY], records[VehicleKernel.NUMBA]
    assert compiled.num_samples == reference.num_samples
    np.testing.assert_array_equal(compiled.times_s, reference.times_s)
    for name in ("pos_ned_m", "vel_ned_mps", "acc_ned_mps2", "thrust_n", "wind_ned_mps"):
        np.testing.assert_allclose(getattr(compiled, name), getattr(reference, name), rtol=0.0, atol=TOLERANCE_M)
    a, b = batches[VehicleKernel.NUMPY], batches[VehicleKernel.NUMBA]
    np.testing.assert_allclose(b.battery.energy_used_j, a.battery.energy_used_j, rtol=1e-12)
    np.testing.assert_allclose(b.battery.charge_used_mah, a.battery.charge_used_mah, rtol=1e-12)
    np.testing.assert_allclose(b.power_w, a.power_w, rtol=1e-12)
    np.testing.assert_allclose(b.body_rates_radps, a.body_rates_radps, rtol=0.0, atol=1e-9)


def test_the_timeout_brakes_and_holds_at_its_steps_in_one_call_or_step_by_step() -> None:
    """A vehicle at 10 m/s hears nothing more: at the first step more than 3 s after its setpoint it brakes
    from its own state at a_max, and holds where that braking ends, ceil(T / dt) steps later. One call of
    600 steps, 600 calls of one step and the numpy model fly the same."""
    start = np.array([[300.0, 200.0, -200.0]])
    vel = np.array([[6.0, 8.0, 0.0]])
    flights = {}
    for label, kernel, chunk in (("one call", VehicleKernel.NUMBA, 600), ("steps", VehicleKernel.NUMBA, 1),
                                 ("numpy", VehicleKernel.NUMPY, 1)):  # fmt: skip
        batch = MultirotorBatch(1, kernel=kernel)
        batch.reset(start, vel)
        batch.set_setpoints(np.ones(1, dtype=bool), start, vel, np.zeros((1, 3)))
        phases = []
        for _ in range(600 // chunk):
            batch.advance(chunk)
            phases.append(int(batch.reference_phase[0]))
        flights[label] = (batch, phases)
    batch, phases = flights["steps"]
    timeout = 301  # the first step that starts more than 3 s after the setpoint at step 0
    assert phases.index(ReferencePhase.BRAKING) + 1 == timeout
    braking_s = 10.0 / batch.params.guided.brake_accel_mps2  # from about 10 m/s: the reference's own speed
    steps_braking = phases.index(ReferencePhase.HOLDING) + 1 - timeout
    assert abs(steps_braking - braking_s / batch.physics_dt_s) <= 2
    assert np.linalg.norm(batch.vel_ned_mps) < 0.05
    np.testing.assert_array_equal(flights["one call"][0]._state, batch._state)  # the calls change nothing
    assert flights["numpy"][1] == phases
    _assert_same_state(flights["numpy"][0], batch, TOLERANCE_M)


def test_the_battery_is_drawn_by_the_flown_energy() -> None:
    """Over a slot flown in chunks: the energy drawn is the trapezoid of P(||v_air||) over the record's
    samples (uavflight.energy); the charge is each chunk's energy at the voltage before it, by hand."""
    pack = BatteryParams()
    body = RotorcraftPowerParams()
    batch = MultirotorBatch(3, wind=GUSTS, seed=list(world_seed_sequences(2, 3)), battery=pack, rotorcraft=body)
    batch.reset(np.array([[100.0, 100.0, -200.0], [500.0, 300.0, -200.0], [800.0, 900.0, -200.0]]))
    record = FlightRecord(3, 101)
    batch.record_state(record)
    charge_mah, energy_j = np.zeros(3), np.zeros(3)
    rng = np.random.default_rng(3)
    for chunk in (10, 15, 0, 25, 10, 40):
        acc = np.zeros((3, 3))
        acc[:, :2] = rng.uniform(-4.0, 4.0, (3, 2))
        batch.set_setpoints(np.ones(3, dtype=bool), batch.pos_ned_m, batch.vel_ned_mps, acc)
        first = record.num_samples - 1
        batch.advance(chunk, record)
        if chunk:
            e = propulsion_energy_j(record.times_s[first:], record.horizontal_airspeed_mps()[:, first:], body)
            soc = 1.0 - energy_j / pack.capacity_j
            volts = pack.cells * (pack.cell_empty_v + soc * (pack.cell_full_v - pack.cell_empty_v))
            charge_mah += e / volts / 3.6
            energy_j += e
    assert record.num_samples == 101
    slot_energy = propulsion_energy_j(record.times_s, record.horizontal_airspeed_mps(), body)
    np.testing.assert_allclose(batch.battery.energy_used_j, slot_energy, rtol=1e-12)
    np.testing.assert_allclose(batch.battery.energy_used_j, energy_j, rtol=1e-12)
    np.testing.assert_allclose(batch.battery.charge_used_mah, charge_mah, rtol=1e-12)
    np.testing.assert_allclose(batch.power_w, propulsion_power_w(record.horizontal_airspeed_mps()[:, -1], body))
    # A second of flight costs at least the least power at any speed (P(V) dips below the hover's).
    assert np.all(batch.battery.energy_used_j > propulsion_power_w(np.linspace(0.0, 30.0, 301), body).min())
    batch.reset(batch.pos_ned_m)
    assert not batch.battery.energy_used_j.any() and not batch.battery.charge_used_mah.any()
    with pytest.raises(ValueError, match="record"):
        MultirotorBatch(1, battery=pack, kernel=VehicleKernel.NUMPY).advance(1)


def test_a_world_flies_the_same_alone_and_in_a_batch() -> None:
    """Each vehicle is stepped on its own: world 1 of three is world 1 alone, bit for bit."""
    seeds = world_seed_sequences(4, 3)
    batch = MultirotorBatch(6, wind=GUSTS, seed=list(seeds), battery=BatteryParams())
    alone = MultirotorBatch(2, wind=GUSTS, seed=[seeds[1]], battery=BatteryParams())
    rng = np.random.default_rng(8)
    start = np.column_stack((rng.uniform(0, 900, (6, 2)), np.full(6, -200.0)))
    batch.reset(start)
    alone.reset(start[2:4])
    for _ in range(30):
        acc = np.zeros((6, 3))
        acc[:, :2] = rng.uniform(-5.0, 5.0, (6, 2))
        batch.set_setpoints(np.ones(6, dtype=bool), batch.pos_ned_m, batch.vel_ned_mps, acc)
        alone.set_setpoints(np.ones(2, dtype=bool), alone.pos_ned_m, alone.vel_ned_mps, acc[2:4])
        batch.advance(10)
        alone.advance(10)
    np.testing.assert_array_equal(batch._state[:, 2:4], alone._state)
    np.testing.assert_array_equal(batch.battery.energy_used_j[2:4], alone.battery.energy_used_j)


def _fly(kernel: VehicleKernel, slots: int, workers: int = 1) -> tuple[list, dict]:
    config = FleetConfig(mode=FlightMode.RUCKIG, wind=GUSTS, vehicle_kernel=kernel, workers=workers)
    fleet = Fleet(2, 3, config=config)
    rng = np.random.default_rng(12)
    fleet.reset(rng.uniform(150.0, 850.0, (2, 3, 2)), seed=6)
    flights = [fleet.step(_random_commands(rng, 2, 3, 5.0)) for _ in range(slots)]
    counts = fleet.link_counts()
    fleet.close()
    return flights, counts


def test_whole_ruckig_slots_agree_with_the_numpy_reference() -> None:
    """The whole chain in gusts under random commands: the flown trajectories, the end states, E_fly, the
    tracking errors and the failsafe are the numpy model's; the MAVLink traffic, the filter's estimates and
    the link counts are the same (the telemetry's float32 fields do not see a difference of 1e-13 m)."""
    numpy_flights, numpy_counts = _fly(VehicleKernel.NUMPY, 25)
    numba_flights, numba_counts = _fly(VehicleKernel.NUMBA, 25)
    worst = 0.0
    for a, b in zip(numpy_flights, numba_flights, strict=True):
        for name in ("flown_pos_xyz_m", "flown_vel_xyz_mps", "pos_xyz_m", "vel_xyz_mps", "tracking_error_max_m"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0.0, atol=TOLERANCE_M, err_msg=name)
        worst = max(worst, float(np.abs(b.flown_pos_xyz_m - a.flown_pos_xyz_m).max()))
        np.testing.assert_allclose(b.energy_fly_j, a.energy_fly_j, rtol=1e-12)
        np.testing.assert_array_equal(b.pos_est_xyz_m, a.pos_est_xyz_m)
        np.testing.assert_array_equal(b.failsafe_active, a.failsafe_active)
    assert 0.0 < worst < TOLERANCE_M  # different code, the same flight
    for name in numpy_counts:
        np.testing.assert_array_equal(numba_counts[name], numpy_counts[name], err_msg=name)


@pytest.mark.slow
def test_a_whole_ruckig_episode_of_the_env_agrees_with_the_numpy_reference() -> None:
    """One whole episode of the env (RUCKIG, gusts, random actions) with each kernel: rewards, infos and the
    episode's figures agree to 1e-9 relative (E_fly to 1e-12; the trajectories to 1e-6 m above)."""
    params = SystemParams(scenario=ScenarioParams(num_ues=4, num_uavs=3, num_slots=60))
    results = {}
    for kernel in VehicleKernel:
        fleet = FleetConfig(mode=FlightMode.RUCKIG, wind=GUSTS, vehicle_kernel=kernel)
        core = MecCore(EnvConfig(params=params, fleet=fleet), num_worlds=2)
        core.reset(3)
        rng = np.random.default_rng(1)
        slots = []
        while True:
            core.act_ues(rng.uniform(size=(2, 4, core.layout.ue_action_dim)))
            result = core.act_uavs(rng.uniform(size=(2, 3, core.layout.uav_action_dim)))
            info = result.info
            arrays = {f.name: np.asarray(getattr(info, f.name), dtype=float) for f in dataclasses.fields(info)}
            slots.append(arrays | {"ue_reward": result.ue_reward, "uav_reward": result.uav_reward})
            if result.truncated:
                break
        results[kernel] = (slots, result.episode)
        core.close()
    (a, end_a), (b, end_b) = results[VehicleKernel.NUMPY], results[VehicleKernel.NUMBA]
    assert len(a) == len(b) == 60
    for slot_a, slot_b in zip(a, b, strict=True):
        for name in slot_a:
            np.testing.assert_allclose(slot_b[name], slot_a[name], rtol=1e-9, atol=1e-9, err_msg=name)
    for f in dataclasses.fields(end_a):
        value = getattr(end_a, f.name)
        if isinstance(value, np.ndarray):
            np.testing.assert_allclose(getattr(end_b, f.name), value, rtol=1e-9, atol=1e-9, err_msg=f.name)


_COMPILE = """
import json
from uavflight.guidance import profile_kernel
from uavflight.vehicle import kernel
seconds = kernel.warm_up() + profile_kernel.warm_up()
# the entry points the planner calls (the functions they call inside numba keep no cache statistics of their own)
used = (kernel.advance_batch, kernel.take_setpoints, profile_kernel.plan_inputs, profile_kernel.plan_outputs)
hits = sum(sum(f.stats.cache_hits.values()) for f in used)
misses = sum(sum(f.stats.cache_misses.values()) for f in used)
print(json.dumps({"seconds": seconds, "hits": hits, "misses": misses}))
"""


@pytest.mark.slow
def test_the_kernel_compiles_once_into_numba_s_cache(tmp_path: Path) -> None:
    """A fresh process with an empty cache (NUMBA_CACHE_DIR) compiles the vehicle and planner kernels and
    writes them there; the next process loads them from there, compiling nothing."""
    env = os.environ | {"NUMBA_CACHE_DIR": str(tmp_path)}

    def run() -> dict:
        done = subprocess.run([sys.executable, "-c", _COMPILE], cwd=ROOT, env=env, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.strip().splitlines()[-1])

    first = run()
    assert first["misses"] >= 4 and first["hits"] == 0
    assert any(tmp_path.rglob("kernel.advance_batch-*.nbi")) and any(tmp_path.rglob("profile_kernel.*.nbi"))
    second = run()
    assert second["misses"] == 0 and second["hits"] >= 4
    assert second["seconds"] < first["seconds"]
