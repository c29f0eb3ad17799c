"""The tasks of one slot: sizes, types and (uncertain) complexities, one task per UE per world.

docs/model.md "Tasks and computing": D_k = (d_k, c_z), d_k ~ U[D_min, D_max] drawn each slot, the type z uniform over
the Z types, the true complexity c = c_hat_z + Delta with |Delta| <= eps_z. Delta is drawn uniformly
inside its bound, per task (the paper bounds it and says nothing of its law; uniform is the
least-informative law on the bound). The planner only knows c_hat_z and eps_z, so it plans with the
worst case c_wc = c_hat_z + eps_z.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mec.params import SystemParams, TaskParams
from mec.streams import WorldRngs, fill_uniform


@dataclass(frozen=True)
class TaskBatch:
    """One task per UE per world. Every array is (B, K).

    size_bits: d_k in bits. type_idx: z in [0, Z), int64. complexity_hat_cpb: c_hat of the type, cycles
    per bit. complexity_true_cpb: c = c_hat + Delta, the complexity the CPUs really spend.
    complexity_error_cpb: eps_z (scalar), the bound on |Delta|.
    """

    size_bits: NDArray[np.float64]
    type_idx: NDArray[np.int64]
    complexity_hat_cpb: NDArray[np.float64]
    complexity_true_cpb: NDArray[np.float64]
    complexity_error_cpb: float

    def __post_init__(self) -> None:
        shape = np.shape(self.size_bits)
        if len(shape) != 2:
            raise ValueError(f"TaskBatch.size_bits must be (B, K), got shape {shape}")
        for name in ("type_idx", "complexity_hat_cpb", "complexity_true_cpb"):
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(
                    f"TaskBatch.{name} must have the shape of size_bits {shape}, "
                    f"got {np.shape(getattr(self, name))}"
                )
        if not np.issubdtype(np.asarray(self.type_idx).dtype, np.integer):
            raise ValueError(
                f"TaskBatch.type_idx must hold integers, got dtype {np.asarray(self.type_idx).dtype}"
            )
        for name in ("size_bits", "complexity_hat_cpb", "complexity_true_cpb"):
            value = np.asarray(getattr(self, name))
            if not ((value > 0) & (value < np.inf)).all():  # NaN fails both
                raise ValueError(f"TaskBatch.{name} must be finite and > 0 everywhere")
        eps = self.complexity_error_cpb
        if isinstance(eps, bool) or not isinstance(eps, int | float) or not np.isfinite(eps) or eps < 0:
            raise ValueError(f"TaskBatch.complexity_error_cpb = {eps!r}: must be a finite number >= 0")

    @property
    def complexity_wc_cpb(self) -> NDArray[np.float64]:
        """c_wc = c_hat + eps_z: (B, K) cycles per bit, the complexity the robust plan budgets for."""
        return self.complexity_hat_cpb + self.complexity_error_cpb


@dataclass(frozen=True)
class KnownTasks:
    """A slot's tasks as a planner knows them: TaskBatch's fields but the true complexity (B, K) each."""

    size_bits: NDArray[np.float64]
    type_idx: NDArray[np.int64]
    complexity_hat_cpb: NDArray[np.float64]
    complexity_error_cpb: float

    @property
    def complexity_wc_cpb(self) -> NDArray[np.float64]:
        """c_wc = c_hat + eps_z, as TaskBatch.complexity_wc_cpb."""
        return self.complexity_hat_cpb + self.complexity_error_cpb


@functools.lru_cache(maxsize=16)
def _complexity_table(tasks: TaskParams) -> NDArray[np.float64]:
    """c_hat_z of every type (TaskParams.complexity_hat_cpb), made once per parameter set, read-only."""
    table = tasks.complexity_hat_cpb
    table.flags.writeable = False
    return table


def draw_tasks(rng: WorldRngs, batch: int, params: SystemParams) -> TaskBatch:
    """Draw one slot's tasks for `batch` worlds of params.num_ues UEs (see the module docstring).

    rng: world i's own generator for each world, or one for all (mec.streams). World i draws one row of
    3 K uniforms: its sizes, its types and its complexity errors.
    """
    if isinstance(batch, bool) or not isinstance(batch, int | np.integer) or batch < 1:
        raise ValueError(f"batch = {batch!r}: must be an integer >= 1")
    return tasks_from_uniforms(params, fill_uniform(rng, np.empty((batch, 3, params.num_ues))))


def tasks_from_uniforms(params: SystemParams, uniforms: NDArray[np.float64]) -> TaskBatch:
    """The tasks of (B, 3, K) U[0, 1) draws: sizes from row 0, types from row 1, complexity errors from row 2.

    The type is floor(U Z), uniform over the Z types (U < 1 keeps U Z below Z in floating point: the
    product rounds to nearest, and Z - Z 2^-53 lies nearer Z's lower neighbour than Z); sizes and errors
    are lo + (hi - lo) U, the numbers of Generator.uniform(lo, hi).
    """
    t = params.tasks
    u = np.asarray(uniforms, dtype=np.float64)
    if u.ndim != 3 or u.shape[1:] != (3, params.num_ues) or not ((u >= 0.0) & (u < 1.0)).all():
        raise ValueError(f"uniforms must be (B, 3, K = {params.num_ues}) in [0, 1), got shape {u.shape}")
    size_bits = t.size_min_bits + (t.size_max_bits - t.size_min_bits) * u[:, 0]
    type_idx = (u[:, 1] * t.num_types).astype(np.int64)
    c_hat = _complexity_table(t).take(type_idx)
    eps = t.complexity_error_cpb
    delta = -eps + (2.0 * eps) * u[:, 2]
    return TaskBatch(
        size_bits=size_bits,
        type_idx=type_idx,
        complexity_hat_cpb=c_hat,
        complexity_true_cpb=c_hat + delta,
        complexity_error_cpb=float(eps),
    )
