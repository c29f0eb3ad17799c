"""What a job costs, for --dry-run's estimate and the ETA of the progress lines: seconds per world-slot on the
2-core development machine, one job per core, calibrated on the CPU time each job of a real sweep reported
(``python -m rl.experiments ues --preset quick --workers 2``: 110 jobs, 12 min), which counts what the machine's
other work does not.

Training (``python -m rl.train``, one torch thread, the flight chain in the job's own process): IDEAL
b-MAPPO measured alone at 614-637 world-slots/s for K = 10, M = 5, 486-497 at K = 20, 392 at K = 30 (353-372 at
M = 6, 437-441 at M = 2), the training loop alone (metrics.csv's sps); a sweep's runs, with their checkpoints,
TensorBoard scalars and final evaluation, cost 1.27 times that in CPU time. RUCKIG: 185-207 world-slots/s
alone at K = 20, M = 5 (0.6 ms more per UAV-slot than IDEAL), and in the quick flight sweep 151-153 s of CPU
per run against IDEAL's 103-108 s for the same 32,000 world-slots (0.3 ms): 0.45 ms. The other learners, in CPU time
against b-MAPPO's in the same sweep: Pure-MAPPO 0.74 (its Gaussian head is cheaper than the Beta), MADDPG 1.16
(1.5 here: its wall time ran 1.5 times its CPU time, and a 60-episode sweep measured it at about 2), DRL+CVX
1.12 (its convex step per slot). Greedy and the other evaluations: the same sweep's CPU times.
"""

from __future__ import annotations

from dataclasses import dataclass

from uavflight.fleet.config import FlightMode


@dataclass(frozen=True)
class StepCosts:
    """Seconds per world-slot (train_*: one training slot with its share of the PPO update and the run's files)."""

    train_base_s: float = 0.76e-3
    train_per_ue_s: float = 0.061e-3
    train_per_uav_s: float = 0.127e-3
    ruckig_per_uav_s: float = 0.45e-3  # the flight chain, per UAV-slot, in training and evaluation alike
    learner_factor: tuple[tuple[str, float], ...] = (("mappo", 0.75), ("maddpg", 1.5), ("bmappo-cvx", 1.15))
    # An evaluation slot against a training slot: a policy's pass (it is evaluated twice, sampled and with its
    # deterministic decision; measured with the mean actions, before issue 17: the decision's association
    # quadrature took it from 12-20 s to about 30 s for 4 default worlds of 200 slots, IDEAL, 2 busy cores) and
    # the heuristic's or random's (measured: 1 s for 2 worlds of 200 slots at K = 10..30).
    learner_eval_factor: float = 0.6
    baseline_eval_factor: float = 0.3
    # Greedy's search per world-slot at K = 20, M = 5 (10 evaluations of 2 worlds of 200 slots, K = 10..30:
    # 155 s of CPU), growing as (K M / 100)^1.57 (measured: 4 worlds at K = 30, M = 6 take 2.5 times those at
    # K = 20, M = 5), times 2.3 in RUCKIG mode (4 worlds at K = 20, M = 5: 120 s against 53 s).
    greedy_per_world_slot_s: float = 0.035
    greedy_exponent: float = 1.57
    greedy_ruckig_factor: float = 2.3
    job_overhead_s: float = 1.5  # a job's own start: building the core, the networks, TensorBoard
    worker_start_s: float = 4.0  # a worker process's imports (torch, ...), once per worker
    # Two jobs side by side on two cores run slower than one alone (memory bandwidth, the rest of the system).
    contention: float = 1.15

    def slot_s(self, num_ues: int, num_uavs: int, flight: FlightMode) -> float:
        """One training world-slot of b-MAPPO at K UEs and M UAVs."""
        base = self.train_base_s + self.train_per_ue_s * num_ues + self.train_per_uav_s * num_uavs
        return base + (self.ruckig_per_uav_s * num_uavs if flight is FlightMode.RUCKIG else 0.0)

    def train_s(self, algo: str, num_ues: int, num_uavs: int, flight: FlightMode, world_slots: int) -> float:
        factor = dict(self.learner_factor).get(algo, 1.0)
        return self.job_overhead_s + factor * self.slot_s(num_ues, num_uavs, flight) * world_slots

    def eval_s(self, policy: str | None, num_ues: int, num_uavs: int, flight: FlightMode, world_slots: int) -> float:
        """An evaluation job: policy None for a learner's (both passes), else a non-learning scheme's."""
        slot = self.slot_s(num_ues, num_uavs, flight)
        if policy is None:
            per = 2 * self.learner_eval_factor * slot
        elif policy == "greedy":
            search = self.greedy_per_world_slot_s * (num_ues * num_uavs / 100) ** self.greedy_exponent
            per = search * (self.greedy_ruckig_factor if flight is FlightMode.RUCKIG else 1.0)
        else:
            per = self.baseline_eval_factor * slot
        return self.job_overhead_s + per * world_slots

    def sweep_s(self, job_s: list[float], workers: int) -> float:
        """Wall time of jobs on workers processes (balanced; the last ones are not split)."""
        if not job_s:
            return 0.0
        busy = sum(job_s) * (self.contention if workers > 1 else 1.0) / workers
        return self.worker_start_s + max(busy, max(job_s))


COSTS = StepCosts()
