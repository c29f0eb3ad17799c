"""Random streams per world: what a world's vehicles draw depends on its own seed only, not on its batch.

World i of a run seeded s has the seed sequence ``SeedSequence(s).spawn(...)[i]`` (made here without
spawning, so it depends on (s, i) alone). A fleet's vehicles come in whole worlds, world-major; each
world's vehicles draw their gusts and their GNSS fix noise from that world's own generators, so the
worlds a worker process flies, or the batch a world is in, change no number.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


def child_seed(seed: np.random.SeedSequence, index: int) -> np.random.SeedSequence:
    """Child `index` of seed, as seed.spawn would make it, without counting a spawn on seed (so the same
    SeedSequence gives the same children however often it is used)."""
    if not isinstance(seed, np.random.SeedSequence):
        raise ValueError(f"seed = {seed!r}: must be a numpy.random.SeedSequence")
    return np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, index), pool_size=seed.pool_size)


def world_seed_sequences(seed: int | None, num_worlds: int) -> tuple[np.random.SeedSequence, ...]:
    """The seed sequences of worlds 0 .. num_worlds - 1 of a run seeded `seed` (None: fresh entropy).

    World i's depends on (seed, i) only: world_seed_sequences(s, 8)[3] is world_seed_sequences(s, 4)[3].
    """
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0):
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0 or None")
    if isinstance(num_worlds, bool) or not isinstance(num_worlds, int | np.integer) or num_worlds < 1:
        raise ValueError(f"num_worlds = {num_worlds!r}: must be an integer >= 1")
    root = np.random.SeedSequence(None if seed is None else int(seed))
    return tuple(child_seed(root, i) for i in range(int(num_worlds)))


def check_world_seeds(seeds: Sequence[np.random.SeedSequence], num_worlds: int) -> tuple[np.random.SeedSequence, ...]:
    """seeds as a tuple, refused unless it holds num_worlds SeedSequences (one per world)."""
    if isinstance(seeds, np.random.SeedSequence | str | bytes) or not isinstance(seeds, Sequence):
        raise ValueError(f"world seeds must be a sequence of {num_worlds} SeedSequences, got {seeds!r}")
    out = tuple(seeds)
    if len(out) != num_worlds or not all(isinstance(s, np.random.SeedSequence) for s in out):
        kinds = sorted({type(s).__name__ for s in out})
        raise ValueError(
            f"world seeds must be {num_worlds} numpy.random.SeedSequence (one per world), got {len(out)} of {kinds}"
        )
    return out


def world_seeds(
    seed: int | Sequence[np.random.SeedSequence] | None, num_worlds: int
) -> tuple[np.random.SeedSequence, ...]:
    """A run's seed (world i gets world_seed_sequences(seed, .)[i]; None: fresh entropy) or one
    SeedSequence per world, as the worlds' seed sequences."""
    if seed is None or isinstance(seed, int | np.integer):
        return world_seed_sequences(seed, num_worlds)
    return check_world_seeds(seed, num_worlds)


class WorldNormals:
    """Standard normals for n vehicles in whole worlds (world-major), each world's from its own generator.

    ``fill(out, axis)`` fills an array whose `axis` runs over the n vehicles: world w's block of vehicles
    comes from world w's generator, in the C order of the block, so a world draws the numbers it would
    draw alone. With one generator (one world of all n vehicles) it is that generator's plain draw.
    """

    def __init__(self, generators: Sequence[np.random.Generator], num_vehicles: int) -> None:
        gens = tuple(generators)
        if not gens or not all(isinstance(g, np.random.Generator) for g in gens):
            raise ValueError(f"generators = {generators!r}: must be one numpy.random.Generator or more")
        if isinstance(num_vehicles, bool) or not isinstance(num_vehicles, int | np.integer) or num_vehicles < 0:
            raise ValueError(f"num_vehicles = {num_vehicles!r}: must be an integer >= 0")
        if num_vehicles % len(gens):
            raise ValueError(f"num_vehicles = {num_vehicles} is not whole worlds of {len(gens)} generators")
        self.generators = gens
        self.num_vehicles = int(num_vehicles)
        self.vehicles_per_world = self.num_vehicles // len(gens)

    @classmethod
    def of(
        cls, seed: int | np.random.SeedSequence | Sequence[np.random.SeedSequence] | None, num_vehicles: int
    ) -> WorldNormals:
        """One world of every vehicle from one seed (an int, a SeedSequence or None), or one world per
        SeedSequence of a sequence (numpy's default generator each)."""
        if seed is None or isinstance(seed, int | np.integer | np.random.SeedSequence):
            return cls([np.random.default_rng(seed)], num_vehicles)
        seeds = tuple(seed)
        if not seeds or not all(isinstance(s, np.random.SeedSequence) for s in seeds):
            raise ValueError(f"seed = {seed!r}: must be an int, a SeedSequence, None or SeedSequences per world")
        return cls([np.random.default_rng(s) for s in seeds], num_vehicles)

    def fill(self, out: NDArray[np.float64], axis: int) -> NDArray[np.float64]:
        """out filled with standard normals, its `axis` (of length n) running over the vehicles; returns out."""
        if out.shape[axis] != self.num_vehicles:
            raise ValueError(f"out's axis {axis} has length {out.shape[axis]}, not the {self.num_vehicles} vehicles")
        if len(self.generators) == 1:
            self.generators[0].standard_normal(out=out)
            return out
        m = self.vehicles_per_world
        block = list(out.shape)
        block[axis] = m
        index: list[slice] = [slice(None)] * out.ndim
        for w, g in enumerate(self.generators):
            index[axis] = slice(w * m, (w + 1) * m)
            out[tuple(index)] = g.standard_normal(tuple(block))
        return out
