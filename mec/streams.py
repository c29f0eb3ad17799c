"""Every world's own random streams, so that no number depends on the batch a world is stepped in.

World i of a run seeded s has the seed sequence ``uavflight.streams.world_seed_sequences(s, B)[i]``,
``SeedSequence(s).spawn(B)[i]``, which depends on (s, i) alone: the same world whether it is stepped
alone, as world i of 8 or of 256, and whoever else shares its batch. Its first child seeds the world's
MEC generator (the positions at reset, then every slot's tasks and channel randoms, in that order), its
second the world's fleet streams (gusts and GNSS noise, uavflight.streams).

The draw functions (mec.scenario, mec.tasks, mec.channel) take ``WorldRngs``: one Generator per world,
world i drawing its rows from its own generator, or one Generator shared by every world. A shared
generator fills a (B, ...) array in one call, which draws the same numbers as filling it world after
world, so both kinds take one path; only the per-world kind makes a world's numbers its own.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from uavflight.streams import child_seed

#: One Generator per world (world i draws from element i), or one shared by all the worlds.
WorldRngs = np.random.Generator | Sequence[np.random.Generator]

#: The children of a world's seed sequence: its MEC generator's and its fleet's.
MEC_CHILD, FLEET_CHILD = 0, 1


def mec_generators(seeds: Sequence[np.random.SeedSequence]) -> tuple[np.random.Generator, ...]:
    """Each world's MEC generator (positions, tasks, channels) from its seed sequence.

    SFC64 rather than default_rng's PCG64: a slot of 256 default worlds draws 410,000 normals, which
    SFC64 gives some 15 % faster (2-core development machine), and its quality serves a simulation as
    well (numpy's documentation: a 2^255 expected period, distinct seeds apart for at least 2^64 draws).
    """
    return tuple(np.random.Generator(np.random.SFC64(child_seed(s, MEC_CHILD))) for s in seeds)


def fleet_seeds(seeds: Sequence[np.random.SeedSequence]) -> tuple[np.random.SeedSequence, ...]:
    """Each world's seed sequence for its fleet (GNSS noise, gusts) from its seed sequence."""
    return tuple(child_seed(s, FLEET_CHILD) for s in seeds)


def _checked(rng: WorldRngs, batch: int) -> WorldRngs:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, Sequence) and len(rng) == batch and all(isinstance(g, np.random.Generator) for g in rng):
        return rng
    raise ValueError(f"rng must be a numpy.random.Generator or {batch} of them (one per world), got {rng!r}")


def fill_uniform(rng: WorldRngs, out: NDArray[np.float64]) -> NDArray[np.float64]:
    """out (B, ...) filled with U[0, 1) draws, row i from world i's generator; returns out."""
    return _fill(rng, out, np.random.Generator.random)


def fill_normal(rng: WorldRngs, out: NDArray[np.float64]) -> NDArray[np.float64]:
    """out (B, ...) filled with standard normals, row i from world i's generator; returns out."""
    return _fill(rng, out, np.random.Generator.standard_normal)


def _fill(rng: WorldRngs, out: NDArray[np.float64], draw: Callable[..., object]) -> NDArray[np.float64]:
    gens = _checked(rng, out.shape[0])
    if isinstance(gens, np.random.Generator):
        draw(gens, out=out)
    else:
        for g, row in zip(gens, out, strict=True):
            draw(g, out=row)
    return out


def select(rng: WorldRngs, worlds: NDArray[np.integer]) -> WorldRngs:
    """The generators of the given worlds (a shared generator stays itself), for redrawing some rows."""
    if isinstance(rng, np.random.Generator):
        return rng
    return [rng[int(i)] for i in worlds]
