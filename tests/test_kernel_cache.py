"""uavflight.kernel_cache: the RUCKIG chain's kernels compiled once, in two processes, and nothing left to compile."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from uavflight import kernel_cache

ROOT = Path(__file__).resolve().parents[1]

# A second process after ensure_compiled: the stamp says there is nothing to do, and 60 RUCKIG slots of two
# worlds (the planner at v_max, so its shrink runs; the guard predicting) compile nothing. The control: a
# function of this script's own, never cached, is seen compiling by the same recorder.
_AFTER = """
import dataclasses, json
import numpy as np
import numba
from numba.core import event
from uavflight import kernel_cache
skipped = kernel_cache.ensure_compiled() is None
with event.install_recorder("numba:compile") as rec:
    from mec.core import EnvConfig, MecCore
    from uavflight.fleet.config import FleetConfig, FlightMode
    cfg = dataclasses.replace(EnvConfig(), fleet=FleetConfig(mode=FlightMode.RUCKIG))
    core = MecCore(cfg, num_worlds=2)
    core.reset(0)
    rng, lay = np.random.default_rng(0), core.layout
    guarded = 0
    for _ in range(60):
        core.act_ues(rng.uniform(size=(2, lay.num_ues, lay.ue_action_dim)))
        actions = rng.uniform(size=(2, lay.num_uavs, lay.uav_action_dim))
        actions[..., 0] = 1.0
        guarded += int(np.sum(core.act_uavs(actions).info.uav_deconflicted))
    core.close()
    chain = sorted({e.data["dispatcher"].py_func.__qualname__ for _, e in rec.buffer if e.is_start})
with event.install_recorder("numba:compile") as rec:
    numba.njit(lambda x: x + 1)(1)
control = len([e for _, e in rec.buffer if e.is_start])
print(json.dumps({"skipped": skipped, "chain": chain, "control": control, "guarded": guarded}))
"""


_ENSURE = "import json; from uavflight import kernel_cache as k; print(json.dumps(k.ensure_compiled()))"


def _python(code: str, cache: Path) -> dict:
    env = os.environ | {"NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_fresh_cache_is_filled_once_and_a_ruckig_flight_then_compiles_nothing(tmp_path: Path) -> None:
    first = _python(
        "import json; from uavflight import kernel_cache as k; print(json.dumps(k.ensure_compiled()))", tmp_path
    )
    assert set(first) == {spec for group in kernel_cache.GROUPS for spec in group} | {"wall"}
    # the children ran at once: the wall time is below the sum of their parts
    assert first["wall"] < sum(v for k, v in first.items() if k != "wall")
    stamps = list(tmp_path.rglob(kernel_cache.STAMP_NAME))
    assert len(stamps) == 1
    after = _python(_AFTER, tmp_path)
    assert after["skipped"] and after["control"] >= 1
    assert after["chain"] == [] and after["guarded"] > 0
    # a stale stamp (other sources) runs the children again, which now load what is cached, and is rewritten
    stamps[0].write_text("stale")
    again = _python(
        "import json; from uavflight import kernel_cache as k; print(json.dumps(k.ensure_compiled()))", tmp_path
    )
    assert again is not None and again["wall"] < first["wall"]
    assert stamps[0].read_text() != "stale"


def test_the_stamp_key_follows_every_byte_of_the_sources(tmp_path: Path) -> None:
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    key = kernel_cache.stamp_key([a, b])
    assert kernel_cache.stamp_key([a, b]) == key
    b.write_text("y = 3\n")
    assert kernel_cache.stamp_key([a, b]) != key


def test_the_kernel_sources_are_the_grouped_modules_files() -> None:
    sources = kernel_cache.kernel_sources()
    names = {(p.parent.name, p.stem) for p in sources}
    assert names == {
        ("guidance", "profile_kernel"),
        ("guidance", "separation_kernel"),
        ("mavlink", "fastcodec"),
        ("vehicle", "uplink"),
        ("ground", "downlink"),
        ("vehicle", "kernel"),
    }


def test_a_child_that_fails_is_reported_with_what_it_printed() -> None:
    with pytest.raises(RuntimeError, match=r"uavflight\.no_such_module:warm_up(?s:.*)ModuleNotFoundError"):
        kernel_cache.compile_kernels(groups=(("uavflight.no_such_module:warm_up",),))


def test_part_seconds_adds_each_module_to_its_part() -> None:
    seconds = {
        "uavflight.mavlink.fastcodec:warm_up": 1.0,
        "uavflight.vehicle.uplink:warm_up": 0.5,
        "uavflight.guidance.separation_kernel:warm_up_reference": 2.0,
        "wall": 9.0,
    }
    assert kernel_cache.part_seconds(seconds) == {"codec": 1.5, "guard": 2.0}
