"""Configs written before the flight layer's restructuring (tests/data/config_bec1b9f.json: rl.train's default
TrainConfig as commit bec1b9f wrote it) read into today's layout, or are refused by name."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from mec import inspect
from mec.config_upgrade import upgrade_train_document
from rl.config import TrainConfig, config_differences

OLD = Path(__file__).parent / "data" / "config_bec1b9f.json"


def _old() -> dict:
    return json.loads(OLD.read_text())


#: The defaults changed since bec1b9f that its file writes out, as config_differences names them; a file keeps
#: what it says (nothing a user gave is changed), so these are the only differences from today's default.
CHANGED_DEFAULTS = [
    "env.fleet.fence.margin_m: 10.0 != 20.0",
    "env.fleet.workers: 2 != 1",
    "mappo.beta_min_concentration: 1.0 != 0.1",
    "mappo.lr_schedule: 'constant' != 'linear'",
    "mappo.uav_cpu_advantage: 'gae' != 'immediate'",
    "mappo.ue_actor: 'mlp' != 'hybrid'",
    "mappo.ue_advantage: 'gae' != 'immediate'",
]


def test_an_old_default_config_is_todays_default_but_for_the_changed_defaults(tmp_path: Path) -> None:
    assert config_differences(TrainConfig.from_file(OLD), TrainConfig()) == CHANGED_DEFAULTS
    assert config_differences(TrainConfig.from_json(OLD.read_text()), TrainConfig()) == CHANGED_DEFAULTS
    # --config in every CLI reads it too (mec.cli.load_config); the fence is no system parameter.
    args = inspect.build_parser().parse_args(["--config", str(OLD)])
    assert inspect.params_from_args(args) == TrainConfig().env.params


def test_moved_values_land_in_their_new_place() -> None:
    old = _old()
    old["env"]["fleet"]["vehicle"]["airframe"]["mass_kg"] = 3.0
    old["env"]["fleet"]["estimator"]["noise"]["horizontal_sigma_m"] = 5.0
    before = copy.deepcopy(old)
    config = TrainConfig.from_json(json.dumps(old))
    assert config.env.params.power.mass_kg == 3.0
    assert config.env.fleet.vehicle.gnss.horizontal_sigma_m == 5.0
    assert old == before  # the input is not changed in place


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        ("air_density_kgpm3", 1.0, "env.fleet.vehicle.airframe.air_density_kgpm3"),
        ("fuselage_drag_area_m2", 0.02, "env.fleet.vehicle.airframe.fuselage_drag_area_m2"),
    ],
)
def test_values_that_no_longer_fit_are_refused_by_name(field: str, value: float, named: str) -> None:
    old = _old()
    old["env"]["fleet"]["vehicle"]["airframe"][field] = value
    with pytest.raises(ValueError, match=named.replace(".", r"\.")) as info:
        TrainConfig.from_json(json.dumps(old), "run/config.json")
    assert "run/config.json" in str(info.value) and "env.params.power" in str(info.value)


def test_both_noise_places_given_is_refused() -> None:
    old = _old()
    old["env"]["fleet"]["vehicle"]["gnss"] = old["env"]["fleet"]["estimator"]["noise"]
    with pytest.raises(ValueError, match="both given"):
        upgrade_train_document(old, "x")


def test_todays_layout_passes_unchanged() -> None:
    today = json.loads(TrainConfig().to_json())
    assert upgrade_train_document(today, "x") is today


def test_mappo_fields_added_later_keep_the_values_an_old_run_had() -> None:
    # bec1b9f wrote its mappo section whole, before the advantage options and the Beta's raw scale existed: the
    # run it describes had GAE everywhere, the full critic state and the plain softplus, whatever today's
    # defaults are.
    mappo = TrainConfig.from_json(OLD.read_text()).mappo
    assert (mappo.critic_state.value, mappo.ue_advantage.value, mappo.uav_cpu_advantage.value) == ("full", "gae", "gae")
    assert (mappo.beta_raw_scale, mappo.beta_min_concentration) == (1.0, 1.0)
    assert mappo.lr_schedule.value == "constant"
    # A section written with the advantage options but before the raw scale.
    old = _old()
    old["mappo"].update(critic_state="persistent", ue_advantage="immediate", uav_cpu_advantage="immediate")
    mappo = TrainConfig.from_json(json.dumps(old)).mappo
    assert mappo.ue_advantage.value == "immediate" and mappo.beta_min_concentration == 1.0
    # One written with the raw scale but before the least concentration (a plain Beta's floor of 1).
    old["mappo"]["beta_raw_scale"] = 2.0
    mappo = TrainConfig.from_json(json.dumps(old)).mappo
    assert (mappo.beta_raw_scale, mappo.beta_min_concentration) == (2.0, 1.0)
    # One written with the least concentration but before the learning-rate schedule (a constant rate).
    old["mappo"]["beta_min_concentration"] = 0.1
    mappo = TrainConfig.from_json(json.dumps(old)).mappo
    assert (mappo.beta_min_concentration, mappo.lr_schedule.value) == (0.1, "constant")


def test_a_partial_mappo_section_takes_todays_defaults() -> None:
    old = _old()
    old["mappo"] = {"learning_rate": 1e-3}
    config = TrainConfig.from_json(json.dumps(old))
    today = TrainConfig().mappo
    assert config.mappo.learning_rate == 1e-3
    assert (config.mappo.ue_advantage, config.mappo.beta_min_concentration) == (
        today.ue_advantage,
        today.beta_min_concentration,
    )
