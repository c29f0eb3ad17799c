"""The flight layer's compiled kernels in numba's cache: compiled the first time in two processes at once.

numba compiles a function when it is first called and, with ``cache=True``, writes it to its cache, from
which every later process loads it in a fraction of a second. Compiled one after the other, the kernels of
a RUCKIG flight (the vehicles, the planner's array work, the MAVLink codec and the separation guard) take
37-40 s on the 2-core development machine, all of it numba's own typing and lowering (its LLVM
optimisation level changes it by 2 %), spread over about sixty functions. Two processes compiling
disjoint halves of them at once halve the wait of a first run (docs/performance.md, "Compile time").

``ensure_compiled()`` does that once per machine and kernel source: two child interpreters compile
``GROUPS`` (each group's ``warm_up`` functions, in order) while this one waits. A stamp file beside numba's
cache of the vehicles' kernel records the sources, numba, Python and CPU it was made for; while it matches,
``ensure_compiled`` does nothing and each kernel loads from the cache when first called, as without this
module. A stamp that lies (the cache deleted
beside it) costs only speed: numba compiles what it misses, in this process, as it would have anyway.

Children that compile the same kernel at once (two test processes on a fresh clone) are safe: numba writes
each cache file under a temporary name and renames it into place.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from uavflight.atomic import write_bytes_atomic

#: The two children's work: "module:function" warm-ups, each returning the seconds it took, balanced on the
#: development machine's compile times: child 1 the RUCKIG guard with the planner it plans with (about 10 + 12 s),
#: child 2 the codec, the links' reading rules that parse with it, and the vehicles (about 9 + 2 + 7 s). The
#: IDEAL guard's own kernels (5 s more) are not among them: an IDEAL run compiles them when it first needs them.
GROUPS: tuple[tuple[str, ...], ...] = (
    ("uavflight.guidance.profile_kernel:warm_up", "uavflight.guidance.separation_kernel:warm_up_reference"),
    (
        "uavflight.mavlink.fastcodec:warm_up",
        "uavflight.vehicle.uplink:warm_up",
        "uavflight.ground.downlink:warm_up",
        "uavflight.vehicle.kernel:warm_up",
    ),
)

#: rl.bench's compile parts: which warm-up counts towards which part.
PARTS = {
    "uavflight.vehicle.kernel": "vehicle",
    "uavflight.guidance.profile_kernel": "planner",
    "uavflight.mavlink.fastcodec": "codec",
    "uavflight.vehicle.uplink": "codec",
    "uavflight.ground.downlink": "codec",
    "uavflight.guidance.separation_kernel": "guard",
}

STAMP_NAME = "uavmec-kernels.stamp"

_CHILD = """
import json, sys
from uavflight.kernel_cache import run_warm_ups
print(json.dumps(run_warm_ups(sys.argv[1:])))
"""


def run_warm_ups(specs: Sequence[str]) -> dict[str, float]:
    """Call each "module:function" warm-up in order; spec -> the seconds it reported."""
    out = {}
    for spec in specs:
        module, _, name = spec.partition(":")
        out[spec] = float(getattr(importlib.import_module(module), name)())
    return out


def compile_kernels(groups: Sequence[Sequence[str]] = GROUPS) -> dict[str, float]:
    """Run each group's warm-ups in a child interpreter of its own, all at once; spec -> its seconds, and
    "wall" -> the seconds the whole took. A child that fails raises RuntimeError with its error output; the
    others are stopped."""
    start = time.perf_counter()
    children = [
        subprocess.Popen(
            [sys.executable, "-c", _CHILD, *group], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for group in groups
    ]
    out: dict[str, float] = {}
    try:
        for group, child in zip(groups, children, strict=True):
            stdout, stderr = child.communicate()
            if child.returncode != 0:
                raise RuntimeError(
                    f"compiling the flight kernels {', '.join(group)} in a child process failed "
                    f"(exit status {child.returncode}):\n{stderr}"
                )
            out.update(json.loads(stdout.strip().splitlines()[-1]))
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.wait()
    out["wall"] = time.perf_counter() - start
    return out


def part_seconds(seconds: dict[str, float]) -> dict[str, float]:
    """compile_kernels' seconds summed by rl.bench's parts (vehicle, planner, codec, guard)."""
    parts: dict[str, float] = {}
    for spec, value in seconds.items():
        if spec != "wall":
            part = PARTS[spec.partition(":")[0]]
            parts[part] = parts.get(part, 0.0) + value
    return parts


def stamp_key(sources: Sequence[Path]) -> str:
    """What the stamp records: a digest of the kernel sources' bytes, numba's and Python's versions, and the
    target numba compiles for (its cache keys each kernel on the same triple, CPU name and features)."""
    import numba
    from numba.core.registry import cpu_target

    digest = hashlib.sha256()
    for path in sources:
        digest.update(Path(path).read_bytes())
    target = cpu_target.target_context.codegen().magic_tuple()
    digest.update(f"{numba.__version__}|{sys.version}|{target}".encode())
    return digest.hexdigest()


def kernel_sources() -> list[Path]:
    """The source files of every module whose kernels the groups compile."""
    modules = {spec.partition(":")[0] for group in GROUPS for spec in group}
    return sorted(Path(importlib.util.find_spec(m).origin) for m in modules)


def stamp_path() -> Path:
    """The stamp's place: the folder numba caches the vehicles' kernel in (NUMBA_CACHE_DIR's or __pycache__)."""
    from uavflight.vehicle import kernel

    return Path(kernel.advance_batch._cache._cache_path) / STAMP_NAME


def ensure_compiled() -> dict[str, float] | None:
    """Compile every flight kernel into numba's cache in two processes at once unless the stamp says it is
    there already (module docstring); compile_kernels' seconds, or None when there was nothing to do.
    NUMBA_DISABLE_JIT (numba's pure-Python mode) has nothing to compile."""
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return None
    path = stamp_path()
    key = stamp_key(kernel_sources())
    try:
        if path.read_text() == key:
            return None
    except OSError:
        pass
    seconds = compile_kernels()
    try:
        write_bytes_atomic(path, key.encode())
    except OSError:
        pass  # a cache folder we may not write: numba then caches elsewhere, and the next run compiles again
    return seconds
