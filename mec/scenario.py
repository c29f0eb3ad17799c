"""Where the UEs stand and where the UAVs start: uniform over the square region, UAVs kept apart.

UEs are uniform over [0, X]^2 (docs/model.md, Table I). UAV starts are uniform over [0, X]^2 conditioned on
every pair being at least d_min apart, drawn by rejection: a world whose draw breaks the separation
redraws all of its UAVs, which keeps the result exactly the conditioned uniform distribution (placing
UAVs one by one against the earlier ones would not be).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from mec.params import SystemParams
from mec.streams import WorldRngs, fill_uniform, select

#: Rejection rounds before giving up. A default world (M = 5, d_min = 50 m, X = 1000 m) is rejected with
#: probability ~0.08, so 1000 rounds fail only for packings that are hopeless in practice.
MAX_PLACEMENT_TRIES = 1000


def _check_batch(batch: int) -> None:
    if isinstance(batch, bool) or not isinstance(batch, int | np.integer) or batch < 1:
        raise ValueError(f"batch = {batch!r}: must be an integer >= 1")


def min_pair_distance_m(xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Smallest pairwise horizontal distance per world.

    xy_m: (B, M, 2) positions in metres. Returns (B,) metres; +inf where M < 2 (no pair to be close).
    """
    diff = xy_m[:, :, None, :] - xy_m[:, None, :, :]
    dist = np.sqrt(np.einsum("bijc,bijc->bij", diff, diff))
    m = xy_m.shape[1]
    dist[:, np.arange(m), np.arange(m)] = np.inf
    return dist.reshape(xy_m.shape[0], -1).min(axis=1)


def draw_positions(
    rng: WorldRngs, batch: int, params: SystemParams
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """UE positions and UAV starts for `batch` independent worlds.

    rng: world i's own generator for each world, or one for all (mec.streams). World i draws its K UE
    positions and M UAV starts as one row of uniforms, then, while its UAVs break the separation, M new
    starts at a time: its numbers do not depend on the other worlds when it has its own generator.
    Returns ue_xy_m (B, K, 2) and uav_xy_m (B, M, 2), metres in the MEC frame (x east, y north).
    Raises ValueError when M UAVs cannot be kept params.flight.separation_min_m apart in the region: at
    once when even the area bound rules it out, otherwise after MAX_PLACEMENT_TRIES rejection rounds.
    """
    _check_batch(batch)
    k, m = params.num_ues, params.num_uavs
    side_m = params.region_size_m
    sep_m = params.flight.separation_min_m
    # Discs of radius d_min/2 around the UAVs are disjoint and lie inside the region grown by d_min/2.
    if m * math.pi * (sep_m / 2.0) ** 2 > (side_m + sep_m) ** 2:
        raise ValueError(
            f"num_uavs = {m}: cannot keep {m} UAVs separation_min_m = {sep_m} m apart in a "
            f"region_size_m = {side_m} m square (their safety discs exceed the area)"
        )
    # U[0, X) as X U[0, 1): the numbers of rng.uniform(0, X).
    xy_m = fill_uniform(rng, np.empty((batch, k + m, 2)))
    xy_m *= side_m
    ue_xy_m, uav_xy_m = xy_m[:, :k].copy(), xy_m[:, k:].copy()
    if m < 2 or sep_m == 0.0:
        return ue_xy_m, uav_xy_m
    bad = np.flatnonzero(min_pair_distance_m(uav_xy_m) < sep_m)
    redraws = 0
    while bad.size > 0 and redraws < MAX_PLACEMENT_TRIES:
        redraw = fill_uniform(select(rng, bad), np.empty((bad.size, m, 2)))
        redraw *= side_m
        uav_xy_m[bad] = redraw
        bad = bad[min_pair_distance_m(redraw) < sep_m]
        redraws += 1
    if bad.size == 0:
        return ue_xy_m, uav_xy_m
    raise ValueError(
        f"num_uavs = {m}: no placement of {m} UAVs separation_min_m = {sep_m} m apart in a "
        f"region_size_m = {side_m} m square found in {MAX_PLACEMENT_TRIES} tries for {bad.size} world(s)"
    )
