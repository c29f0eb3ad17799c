"""Configurations written by earlier versions, read into today's layout.

A run folder's ``config.json``, a ``--config`` file and a checkpoint's config are rl.train's TrainConfig
layout (``env.params.*``, ``env.fleet.*``, ...). Two fields moved with the restructuring of the flight layer
(docs/design.md), and documents written before it are upgraded here before they are read:

* the airframe's mass, fuselage drag area and air density (``env.fleet.vehicle.airframe``) are the rotorcraft's
  of ``env.params.power`` (docs/model.md, "One airframe"): the mass moves there; the drag area and the density
  must be the ones the power model gives (d0 s A0, rho_air), since a run that flew one value and priced another
  has no single equivalent today, and such a document is refused by name rather than changed;
* the GNSS fix noise (``env.fleet.estimator.noise``) is the vehicle's sensor, ``env.fleet.vehicle.gnss``.

A document in today's layout passes unchanged; the input is never modified in place.
"""

from __future__ import annotations

import copy
import math
from typing import Any

from uavflight.energy import RotorcraftPowerParams

_OLD_AIRFRAME_FIELDS = ("mass_kg", "fuselage_drag_area_m2", "air_density_kgpm3")


def upgrade_train_document(document: Any, where: str) -> Any:
    """document (TrainConfig layout, parsed JSON) in today's layout; ValueError naming ``where`` and the field
    when an old document holds values that today's layout cannot express (module docstring)."""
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
                f"vehicle now flies with the rotorcraft's value (docs/model.md, \"One airframe\"): set it through "
                "env.params.power instead"
            )


def _product(*values: Any) -> Any:
    if not all(isinstance(v, int | float) for v in values):
        return None
    return math.prod(values)
