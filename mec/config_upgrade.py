"""Configurations written by earlier versions, read into today's layout.

A run folder's ``config.json``, a ``--config`` file and a checkpoint's config are rl.train's TrainConfig
layout (``env.params.*``, ``env.fleet.*``, ...). Two fields moved with the restructuring of the flight layer
(docs/design.md), and documents written before it are upgraded here before they are read:

* the airframe's mass, fuselage drag area and air density (``env.fleet.vehicle.airframe``) are the rotorcraft's
  of ``env.params.power`` (docs/model.md, "One airframe"): the mass moves there; the drag area and the density
  must be the ones the power model gives (d0 s A0, rho_air), since a run that flew one value and priced another
  has no single equivalent today, and such a document is refused by name rather than changed;
* the GNSS fix noise (``env.fleet.estimator.noise``) is the vehicle's sensor, ``env.fleet.vehicle.gnss``.

Fields added to ``mappo`` later are filled in with the value they had before they existed, for documents that
rl.train wrote whole before them: a field a document leaves out otherwise takes today's default, which for a
field whose default has changed since would silently be another run than the one written (another policy
from the same network weights, in the case of the Beta heads' shape). A ``mappo`` section is taken to be
written whole when it names every field of the first layout (``_MAPPO_FIRST_FIELDS``); one that names them
all but a later generation's fields was written before that generation.

A document in today's layout passes unchanged; the input is never modified in place.
"""

from __future__ import annotations

import copy
import math
from typing import Any

from uavflight.energy import RotorcraftPowerParams

_OLD_AIRFRAME_FIELDS = ("mass_kg", "fuselage_drag_area_m2", "air_density_kgpm3")

#: The ``mappo`` fields rl.train wrote at bec1b9f, the oldest layout read here.
_MAPPO_FIRST_FIELDS = frozenset(
    (
        "learning_rate",
        "gamma",
        "gae_lambda",
        "ue_gae_lambda",
        "clip_ratio",
        "value_clip",
        "entropy_coef",
        "value_coef",
        "huber_delta",
        "max_grad_norm",
        "epochs",
        "minibatches",
        "ue_hidden",
        "uav_hidden",
        "critic_hidden",
        "gaussian_init_std",
        "reward_clip",
        "ue_actor",
    )
)

#: The ``mappo`` fields added since, generation by generation, each with the value a run had before it.
_MAPPO_LATER_FIELDS: tuple[dict[str, Any], ...] = (
    {"critic_state": "full", "ue_advantage": "gae", "uav_cpu_advantage": "gae"},  # 34f8197
    {"beta_raw_scale": 1.0},  # 7451491
    {"beta_min_concentration": 1.0},  # bba4de6
    {"lr_schedule": "constant"},  # the linear learning-rate decay
)


def upgrade_train_document(document: Any, where: str) -> Any:
    """document (TrainConfig layout, parsed JSON) in today's layout; ValueError naming ``where`` and the field
    when an old document holds values that today's layout cannot express (module docstring)."""
    document = _fill_later_mappo_fields(document)
    if not isinstance(document, dict) or not isinstance(document.get("env"), dict):
        return document
    env = document["env"]
    fleet = env.get("fleet")
    if not isinstance(fleet, dict):
        return document
    vehicle = fleet.get("vehicle") if isinstance(fleet.get("vehicle"), dict) else {}
    airframe = vehicle.get("airframe") if isinstance(vehicle.get("airframe"), dict) else {}
    estimator = fleet.get("estimator") if isinstance(fleet.get("estimator"), dict) else {}
    if not any(name in airframe for name in _OLD_AIRFRAME_FIELDS) and "noise" not in estimator:
        return document
    document = copy.deepcopy(document)
    fleet = document["env"]["fleet"]
    params = document["env"].setdefault("params", {})
    if not isinstance(params, dict):
        return document
    if any(name in airframe for name in _OLD_AIRFRAME_FIELDS):
        _move_airframe(fleet["vehicle"]["airframe"], params.setdefault("power", {}), where)
    if "noise" in estimator:
        vehicle = fleet.setdefault("vehicle", {})
        if "gnss" in vehicle:
            raise ValueError(
                f"{where}: env.fleet.estimator.noise and env.fleet.vehicle.gnss are both given; the GNSS noise is "
                "the vehicle's sensor now: keep env.fleet.vehicle.gnss only"
            )
        vehicle["gnss"] = fleet["estimator"].pop("noise")
    return document


def _move_airframe(airframe: dict, power: dict, where: str) -> None:
    defaults = RotorcraftPowerParams()

    def power_value(name: str) -> Any:
        return power.get(name, getattr(defaults, name))

    if "mass_kg" in airframe:
        mass = airframe.pop("mass_kg")
        if "mass_kg" in power and power["mass_kg"] != mass:
            raise ValueError(
                f"{where}: env.fleet.vehicle.airframe.mass_kg = {mass!r} and env.params.power.mass_kg = "
                f"{power['mass_kg']!r}; the mass is the rotorcraft's, env.params.power.mass_kg only"
            )
        power["mass_kg"] = mass
    expected = {
        "air_density_kgpm3": ("env.params.power.air_density_kgpm3", power_value("air_density_kgpm3")),
        "fuselage_drag_area_m2": (
            "d0 s A0 of env.params.power",
            _product(*(power_value(n) for n in ("fuselage_drag_ratio", "rotor_solidity", "rotor_disc_area_m2"))),
        ),
    }
    for name, (source, value) in expected.items():
        if name not in airframe:
            continue
        old = airframe.pop(name)
        numbers = isinstance(old, int | float) and isinstance(value, int | float)
        if not (numbers and math.isclose(old, value, rel_tol=1e-12)):
            raise ValueError(
                f"{where}: env.fleet.vehicle.airframe.{name} = {old!r} differs from {source} = {value!r}; the "
                f'vehicle now flies with the rotorcraft\'s value (docs/model.md, "One airframe"): set it through '
                "env.params.power instead"
            )


def _product(*values: Any) -> Any:
    if not all(isinstance(v, int | float) for v in values):
        return None
    return math.prod(values)


def _fill_later_mappo_fields(document: Any) -> Any:
    """document with the mappo fields added after it was written set to their values of then (module docstring)."""
    if not isinstance(document, dict) or not isinstance(document.get("mappo"), dict):
        return document
    mappo = document["mappo"]
    if not _MAPPO_FIRST_FIELDS <= mappo.keys():
        return document
    missing = {}
    for generation in _MAPPO_LATER_FIELDS:
        if not generation.keys() & mappo.keys():
            missing.update(generation)
        elif missing:
            return document  # a later generation without an earlier one: not written by rl.train, leave it be
    if not missing:
        return document
    document = copy.deepcopy(document)
    document["mappo"].update(missing)
    return document
