"""rl.score: the normalised UE score by hand, its references on the very worlds of an evaluation (against the
core itself), their cache, and rl.evaluate's score on a tiny scenario."""

from __future__ import annotations

import dataclasses
import json

import pytest

from mec import best_response
from mec.best_response import BestResponseConfig, Placement
from mec.core import EnvConfig
from mec.params import SystemParams
from rl import evaluate, score
from rl.baselines import HeuristicController
from rl.score import ReferenceCache, References, evaluation_references, normalised_score, score_fields
from rl.trainer import EVAL_STREAM, derived_seed, evaluation_episode
from uavflight.fleet.config import FleetConfig, FlightMode


def _env(k: int = 4, m: int = 2, slots: int = 3) -> EnvConfig:
    p = SystemParams()
    params = dataclasses.replace(p, scenario=dataclasses.replace(p.scenario, num_ues=k, num_uavs=m, num_slots=slots))
    return EnvConfig(params=params, fleet=FleetConfig(mode=FlightMode.IDEAL))


@pytest.mark.parametrize(
    ("r", "want"),
    [(-3.5, 0.0), (-2.5, 1.0), (-3.0, 0.5), (-3.25, 0.25), (-2.0, 1.5), (-4.0, -0.5)],
)
def test_the_score_by_hand(r: float, want: float) -> None:
    # R_random = -3.5, R_ceiling = -2.5: a gap of 1, so S is R's distance above random. Above the reference
    # (a per-slot reference, not a bound) S exceeds 1; below random it is negative.
    assert normalised_score(r, -3.5, -2.5) == pytest.approx(want, abs=1e-15)


@pytest.mark.parametrize(("r_random", "r_ceiling"), [(-3.0, -3.0), (-2.0, -3.0)])
def test_an_undefined_score_is_refused_and_reported_as_such(r_random: float, r_ceiling: float) -> None:
    with pytest.raises(ValueError, match="undefined here: the reference's UE reward R_ceiling"):
        normalised_score(-2.9, r_random, r_ceiling)
    references = References(0, ({"ue_reward": r_random},), ({"ue_reward": r_ceiling},))
    fields = score_fields(-2.9, references)
    assert fields["ue_score"] is None and "not above the random policy's" in fields["ue_score_note"]
    assert fields["ue_reward_random"] == r_random and fields["ue_reward_ceiling"] == r_ceiling
    with pytest.raises(ValueError, match="finite"):
        normalised_score(float("nan"), -3.5, -2.5)


def test_the_references_are_played_on_the_evaluations_own_worlds() -> None:
    # The heuristic row of the best-response study, with the UAVs hovering at their starts, is the heuristic
    # baseline evaluated through the core on the same seed (IDEAL flight, its UAVs at rest where they start):
    # the same positions, tasks and channels, world by world.
    env = _env()
    seed, worlds = 5, 3
    summary = evaluation_episode(env, HeuristicController(), worlds, seed)
    config = BestResponseConfig(placement=Placement.START, rho_points=3, share_points=3, max_sweeps=1)
    rows = best_response.run_best_response_in_worlds(env.params, derived_seed(seed, EVAL_STREAM), worlds, config)
    for w in range(worlds):
        core = summary.world(w)
        heuristic = rows[w]["heuristic"]
        for key in ("ue_reward", "uav_reward", "weighted_energy_j", "ue_energy_j", "uav_energy_j"):
            assert heuristic[key] == pytest.approx(core[key], rel=1e-12), (w, key)
        for key in ("deadline_met_wc", "deadline_met_real"):
            assert heuristic[key] == core[key], (w, key)
    assert len({summary.world(w)["ue_reward"] for w in range(worlds)}) == worlds


def test_references_come_from_the_cache_the_second_time(tmp_path, monkeypatch) -> None:
    env = _env(slots=2)
    cache = ReferenceCache(tmp_path / "refs")
    first = evaluation_references(env, 2, 1, cache)
    assert first.ceiling_ue_reward > first.random_ue_reward
    assert len(list((tmp_path / "refs").glob("*.json"))) == 2  # one file for each reference, per world inside

    def refuse(*args, **kwargs):
        raise AssertionError("computed again")

    monkeypatch.setattr(score, "run_best_response_in_worlds", refuse)
    monkeypatch.setattr(score, "evaluation_episode", refuse)
    assert evaluation_references(env, 2, 1, cache) == first
    assert evaluation_references(env, 1, 1, cache).ceiling == first.ceiling[:1]  # a world is a world
    with pytest.raises(AssertionError, match="computed again"):  # another scenario is another key
        evaluation_references(_env(k=3, slots=2), 2, 1, cache)
    with pytest.raises(AssertionError, match="computed again"):  # nothing is kept without a folder
        evaluation_references(env, 2, 1, ReferenceCache(None))


def test_references_are_the_same_numbers_whether_cached_or_not(tmp_path) -> None:
    env = _env(slots=2)
    fresh = evaluation_references(env, 2, 3, ReferenceCache(None))
    cached = evaluation_references(env, 2, 3, ReferenceCache(tmp_path))
    assert cached == fresh == evaluation_references(env, 2, 3, ReferenceCache(tmp_path))
    best = best_response.run_best_response_in_worlds(env.params, derived_seed(3, EVAL_STREAM), 2, score.CEILING)
    assert fresh.ceiling == tuple(w["ue_uav_best"] for w in best)


def test_rl_evaluate_reports_the_score_of_a_baseline_on_a_tiny_scenario(tmp_path, run_main) -> None:
    scenario = ["--ues", "4", "--uavs", "2", "--set", "env.params.scenario.num_slots=3", "--flight", "ideal"]
    common = [*scenario, "--episodes", "2", "--json", "--no-progress", "--reference-cache", tmp_path]
    done = run_main(evaluate.main, "--policy", "heuristic", *common)
    assert done.returncode == 0, done.stderr
    heuristic = json.loads(done.stdout)
    s = (heuristic["ue_reward"] - heuristic["ue_reward_random"]) / (
        heuristic["ue_reward_ceiling"] - heuristic["ue_reward_random"]
    )
    assert heuristic["ue_score"] == pytest.approx(s, rel=1e-12) and heuristic["score_worlds"] == 2
    assert heuristic["ue_reward_ceiling"] > heuristic["ue_reward_random"]
    assert "computing the score's references" in done.stderr
    done = run_main(evaluate.main, "--policy", "random", *common)
    random = json.loads(done.stdout)
    assert random["ue_score"] == 0.0  # the reference's random policy, on the same worlds
    assert random["ue_reward_ceiling"] == heuristic["ue_reward_ceiling"]
    assert "computing the score's references" not in done.stderr  # cached
    done = run_main(evaluate.main, "--policy", "heuristic", *common, "--no-score")
    assert "ue_score" not in json.loads(done.stdout)
    done = run_main(evaluate.main, "--policy", "heuristic", *scenario, "--episodes", "2", "--no-progress", "--no-score")
    assert done.returncode == 0 and "ue_reward" in done.stdout


def test_rl_evaluate_scores_a_checkpoint_and_says_how_it_acted(tiny_run, tmp_path, run_main) -> None:
    args = ["--checkpoint", tiny_run / "checkpoint.pt", "--episodes", "2", "--json", "--reference-cache", tmp_path]
    figures = {}
    for action in ("sample", "decision", "mean"):
        done = run_main(evaluate.main, *args, "--action", action)
        assert done.returncode == 0, done.stderr
        figures[action] = json.loads(done.stdout)
        assert figures[action]["action"] == action and isinstance(figures[action]["ue_score"], float)
    default = json.loads(run_main(evaluate.main, *args).stdout)
    assert default == figures["sample"]  # the default, and the same numbers run after run
    assert len({f["ue_reward"] for f in figures.values()}) == 3
    summary = json.loads((tiny_run / "summary.json").read_text())["evaluation"]
    assert summary["action"] == "sample" and summary["ue_reward"] == default["ue_reward"]  # the run's seed is 0
    done = run_main(evaluate.main, "--policy", "random", "--action", "mean")
    assert done.returncode == 2 and "--action applies to a checkpoint" in done.stderr


def test_the_default_cache_folder_follows_xdg_cache_home(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert score.default_cache_dir() == tmp_path / "uavmec" / "references"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert score.default_cache_dir().parts[-3:] == (".cache", "uavmec", "references")
