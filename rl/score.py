"""The normalised UE score of docs/model.md (decision 15), on the very worlds of an evaluation:

    S = (R - R_random) / (R_ceiling - R_random)

R is the UE reward per UE-slot of what is scored; R_random the uniform-random policy's (rl.baselines.
RandomController); R_ceiling the UE reward of mec.best_response's UEs-and-UAVs row (``ue_uav_best``) with the
UAVs hovering at their UEs' centroids (``Placement.CENTROIDS``). S = 0 is the random policy, S = 1 that
reference. The reference is a per-slot, full-knowledge one, not a bound on everything a policy can do: its
agents know the slot's realised channels and each other's decisions, which no policy does, but its UAVs hover
at P(0) (a policy whose UAVs fly near the power-minimising speed spends less on flight, which enters every
UE's reward through omega E_fly), it searches a grid of rho in sweeps that can stop before an equilibrium,
and a slot's best responses are not the best team play; so S above 1 is possible.

The same scenario and seeds. An evaluation (rl.trainer.evaluation_episode(env, controller, B, seed)) plays the
B worlds MecCore.reset(derived_seed(seed, EVAL_STREAM)) draws. R_random is the random policy evaluated just so
(the same environment, flight mode included, the same B and seed: the same worlds and flight chain, its actions
from its own per-world streams of seed); R_ceiling is mec.best_response.run_best_response_in_worlds on those
worlds' seed sequences: the same UE positions, UAV starts, tasks and channel randoms, slot for slot, with the
UAVs at their UEs' centroids instead of where a policy flew them. So R, R_random and R_ceiling are means over
identical worlds. rl.compare's learner rows are training episodes, whose worlds change every iteration; their
S uses the references of the baselines' evaluation worlds of the same scenario (rl.compare's docstring).

Cost and cache. The reference costs some 40-60 s per world-episode of the default scenario (mec.best_response),
the random policy one evaluation. A world's figures depend on its own seed sequence alone (uavflight.streams),
so both are cached per world, in one JSON file per (what, everything that decides its numbers) under
``--reference-cache`` (default ``$XDG_CACHE_HOME/uavmec/references``, else ``~/.cache/uavmec/references``):
the key holds the configuration, the evaluation's seed and a digest of the source of the packages that compute
the numbers (mec, uavflight, and rl.baselines for the random policy), so an edit to any of them computes the
references anew rather than reading stale ones. Files are written atomically; two processes filling one file
at once can lose each other's worlds (they are then computed again), never corrupt it.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mec.best_response import BestResponseConfig, Placement, run_best_response_in_worlds
from mec.config_io import to_jsonable, write_json_atomic
from mec.core import EnvConfig
from mec.progress import Progress
from rl.baselines import RandomController
from rl.trainer import EVAL_STREAM, derived_seed, evaluation_episode
from uavflight.streams import world_seeds

#: The row and placement of mec.best_response that R_ceiling is (module docstring).
CEILING_ROW = "ue_uav_best"
CEILING = BestResponseConfig(placement=Placement.CENTROIDS)
#: Worlds of one batch of the best-response search: a batch's arrays grow with it, its time per world does not.
BEST_RESPONSE_BATCH = 4
#: The packages (and module) whose source decides the cached numbers (module docstring).
_SOURCES = ("mec", "uavflight", "rl/baselines.py")


def default_cache_dir() -> Path:
    """$XDG_CACHE_HOME/uavmec/references, or ~/.cache/uavmec/references."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "uavmec" / "references"


@functools.cache
def source_digest() -> str:
    """sha256 of the source files of _SOURCES (paths and contents), the code part of every cache key."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for name in _SOURCES:
        path = root / name
        for file in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(str(file.relative_to(root)).encode() + b"\0" + file.read_bytes() + b"\0")
    return digest.hexdigest()


class ReferenceCache:
    """Per-world figures in JSON files under a folder (module docstring); folder None caches nothing."""

    def __init__(self, folder: Path | None) -> None:
        self.folder = None if folder is None else Path(folder)

    def _path(self, key: dict[str, Any]) -> Path:
        assert self.folder is not None
        text = json.dumps(key, sort_keys=True)
        return self.folder / f"{key['what']}-{hashlib.sha256(text.encode()).hexdigest()[:20]}.json"

    def load(self, key: dict[str, Any]) -> dict[int, Any]:
        """{world index: figures} stored under key (none for a missing, unreadable or foreign file)."""
        if self.folder is None:
            return {}
        try:
            document = json.loads(self._path(key).read_text())
        except (OSError, ValueError):
            return {}
        if not isinstance(document, dict) or document.get("key") != key or not isinstance(document.get("worlds"), dict):
            return {}
        return {int(i): figures for i, figures in document["worlds"].items()}

    def store(self, key: dict[str, Any], worlds: dict[int, Any]) -> None:
        """Add worlds to what is stored under key (creating the folder)."""
        if self.folder is None:
            return
        merged = {**self.load(key), **worlds}
        self.folder.mkdir(parents=True, exist_ok=True)
        document = {"key": key, "worlds": {str(i): merged[i] for i in sorted(merged)}}
        write_json_atomic(self._path(key), document)


def _random_key(env: EnvConfig, seed: int) -> dict[str, Any]:
    """What decides the random policy's figures: the environment (flight chain included; the number of flight
    workers changes no number, uavflight.fleet.config), the evaluation's seed (its actions' streams) and its
    worlds' seed, and the code."""
    fleet = dataclasses.replace(env.fleet, workers=1)
    return {
        "what": "random",
        "env": to_jsonable(dataclasses.replace(env, fleet=fleet)),
        "seed": seed,
        "eval_seed": derived_seed(seed, EVAL_STREAM),
        "code": source_digest(),
    }


def _best_response_key(env: EnvConfig, seed: int, config: BestResponseConfig) -> dict[str, Any]:
    """What decides the best responses' figures: the system's parameters (the UAVs hover: no flight chain),
    the search, the evaluation worlds' seed and the code."""
    return {
        "what": "best_response",
        "params": to_jsonable(env.params),
        "config": to_jsonable(config),
        "eval_seed": derived_seed(seed, EVAL_STREAM),
        "code": source_digest(),
    }


def best_response_worlds(
    env: EnvConfig,
    worlds: int,
    seed: int,
    config: BestResponseConfig,
    cache: ReferenceCache,
    progress: Progress | None = None,
) -> list[dict[str, dict[str, float]]]:
    """mec.best_response's three rows (run_best_response_in_worlds) in each of the `worlds` worlds that
    rl.trainer.evaluation_episode(env, ., worlds, seed) plays, the cached worlds read, the others computed in
    batches of BEST_RESPONSE_BATCH and stored; progress, if given, counts their world-slots."""
    key = _best_response_key(env, seed, config)
    have = cache.load(key)
    missing = [i for i in range(worlds) if i not in have]
    sequences = world_seeds(derived_seed(seed, EVAL_STREAM), worlds)
    for start in range(0, len(missing), BEST_RESPONSE_BATCH):
        batch = missing[start : start + BEST_RESPONSE_BATCH]
        on_slot = None if progress is None else functools.partial(progress.update, len(batch))
        figures = run_best_response_in_worlds(env.params, [sequences[i] for i in batch], len(batch), config, on_slot)
        new = dict(zip(batch, figures, strict=True))
        cache.store(key, new)
        have.update(new)
    return [have[i] for i in range(worlds)]


def random_worlds(
    env: EnvConfig, worlds: int, seed: int, cache: ReferenceCache, progress: Progress | None = None
) -> list[dict[str, float]]:
    """The uniform-random policy's episode figures (mec.episode_stats' EpisodeSummary.world) in each of the
    `worlds` worlds of rl.trainer.evaluation_episode(env, ., worlds, seed), RandomController(seed) acting (the
    random baseline of rl.compare and rl.evaluate); read from the cache when all are there, else evaluated
    whole (its actions' streams are per world too, but a world cannot be played apart from its batch's
    controller) and stored; progress, if given, counts its world-slots once it is done."""
    key = _random_key(env, seed)
    have = cache.load(key)
    if all(i in have for i in range(worlds)):
        return [have[i] for i in range(worlds)]
    summary = evaluation_episode(env, RandomController(seed), worlds, seed)
    if progress is not None:
        progress.update(worlds * env.params.scenario.num_slots)
    new = {i: summary.world(i) for i in range(worlds)}
    cache.store(key, new)
    return [new[i] for i in range(worlds)]


@dataclass(frozen=True)
class References:
    """R_random and R_ceiling of an evaluation's worlds (seed, one entry per world in each)."""

    seed: int
    random: tuple[dict[str, float], ...]  # the random policy's figures per world
    ceiling: tuple[dict[str, float], ...]  # the ue_uav_best row's figures per world, UAVs at the centroids

    @property
    def random_ue_reward(self) -> float:
        return float(np.mean([w["ue_reward"] for w in self.random]))

    @property
    def ceiling_ue_reward(self) -> float:
        return float(np.mean([w["ue_reward"] for w in self.ceiling]))


def evaluation_references(
    env: EnvConfig,
    worlds: int,
    seed: int,
    cache: ReferenceCache,
    progress: Callable[[int], Progress] | None = None,
) -> References:
    """R_random and R_ceiling on the worlds of rl.trainer.evaluation_episode(env, ., worlds, seed); progress,
    if given, makes the Progress that counts the world-slots still to compute, from their number (0 when all
    are cached: nothing to show)."""
    if isinstance(worlds, bool) or not isinstance(worlds, int) or worlds < 1:
        raise ValueError(f"worlds = {worlds!r}: must be a whole number >= 1")
    if progress is None:
        return references(env, worlds, seed, cache)
    with progress(missing_world_slots(env, worlds, seed, cache)) as counter:
        return references(env, worlds, seed, cache, counter)


def references(
    env: EnvConfig, worlds: int, seed: int, cache: ReferenceCache, progress: Progress | None = None
) -> References:
    """evaluation_references with a Progress of its world-slots (or none) given."""
    random = random_worlds(env, worlds, seed, cache, progress)
    ceiling = best_response_worlds(env, worlds, seed, CEILING, cache, progress)
    return References(seed, tuple(random), tuple(w[CEILING_ROW] for w in ceiling))


def missing_best_response_slots(
    env: EnvConfig, worlds: int, seed: int, config: BestResponseConfig, cache: ReferenceCache
) -> int:
    """World-slots of best_response_worlds(env, worlds, seed, config, cache) still to compute."""
    have = cache.load(_best_response_key(env, seed, config))
    return env.params.scenario.num_slots * sum(i not in have for i in range(worlds))


def missing_world_slots(env: EnvConfig, worlds: int, seed: int, cache: ReferenceCache) -> int:
    """World-slots of evaluation_references still to compute: the random evaluation's (whole, unless every
    world is cached) and the best-response worlds that are not cached."""
    random_have = cache.load(_random_key(env, seed))
    random_missing = 0 if all(i in random_have for i in range(worlds)) else worlds
    slots = env.params.scenario.num_slots * random_missing
    return slots + missing_best_response_slots(env, worlds, seed, CEILING, cache)


def normalised_score(r: float, r_random: float, r_ceiling: float) -> float:
    """S = (r - r_random) / (r_ceiling - r_random) (module docstring). ValueError when it is undefined: a
    reward that is not finite, or a reference no better than random (r_ceiling <= r_random: nothing to
    normalise by; on any real scenario the reference is far above random)."""
    for name, value in (("R", r), ("R_random", r_random), ("R_ceiling", r_ceiling)):
        if not math.isfinite(value):
            raise ValueError(f"the normalised score needs finite UE rewards: {name} = {value!r}")
    if not r_ceiling > r_random:
        raise ValueError(
            f"the normalised score is undefined here: the reference's UE reward R_ceiling = {r_ceiling:.6g} is not "
            f"above the random policy's R_random = {r_random:.6g} on these worlds"
        )
    return (r - r_random) / (r_ceiling - r_random)


def score_fields(r: float, references: References) -> dict[str, Any]:
    """What a report gains beside the UE reward r: ue_score (S; None where undefined, with ue_score_note
    saying why), ue_reward_random and ue_reward_ceiling (R_random, R_ceiling), and score_worlds."""
    r_random, r_ceiling = references.random_ue_reward, references.ceiling_ue_reward
    out: dict[str, Any] = {}
    try:
        out["ue_score"] = normalised_score(r, r_random, r_ceiling)
    except ValueError as exc:
        out["ue_score"], out["ue_score_note"] = None, str(exc)
    out.update(ue_reward_random=r_random, ue_reward_ceiling=r_ceiling, score_worlds=len(references.ceiling))
    return out


def add_score_arguments(parser: argparse.ArgumentParser) -> None:
    """--no-score and --reference-cache DIR (the module docstring says what they change)."""
    parser.add_argument(
        "--no-score",
        action="store_true",
        help="leave out the normalised UE score S and its references (the best responses cost some 40-60 s "
        "per world-episode the first time, then come from the cache)",
    )
    parser.add_argument(
        "--reference-cache",
        type=Path,
        default=default_cache_dir(),
        metavar="DIR",
        help="where the score's references are cached per world (default %(default)s)",
    )
