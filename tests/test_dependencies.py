"""The declared runtime dependencies are what the packages import: nothing missing, nothing unused.

Read from the installed metadata of the project (``pip install -e .`` writes it from pyproject.toml) and from
the import statements of the four packages, mapped to distributions by importlib.metadata.
"""

from __future__ import annotations

import ast
import re
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("uavflight", "mec", "rl", "missions")
# Declared for a user that imports nothing yet: the JSBSim F450 vehicle (issue 19).
DECLARED_AHEAD = {"jsbsim"}
# Needed through another package's import: torch.utils.tensorboard writes through the tensorboard package.
INDIRECT = {"torch.utils.tensorboard": "tensorboard"}
# Optional extras whose packages the code imports only where they are needed, with a clear error without them
# (rl.experiments' Ray executor: "pip install -e '.[cluster]'").
OPTIONAL_EXTRAS = ("cluster",)


def _imported_modules() -> set[str]:
    names: set[str] = set()
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    names.update(alias.name for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    names.add(node.module)
    return names


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _declared_runtime() -> set[str]:
    requires = metadata.requires("uavmec") or []
    runtime = [r for r in requires if "extra ==" not in r]
    return {_normalise(re.split(r"[<>=!~;\[ ]", r, maxsplit=1)[0]) for r in runtime}


def _declared_optional() -> set[str]:
    requires = metadata.requires("uavmec") or []
    optional = [r for r in requires if any(re.search(rf"extra == ['\"]{e}['\"]", r) for e in OPTIONAL_EXTRAS)]
    return {_normalise(re.split(r"[<>=!~;\[ ]", r, maxsplit=1)[0]) for r in optional}


def _needed_distributions() -> set[str]:
    by_module = metadata.packages_distributions()
    needed = set()
    for module in _imported_modules():
        top = module.split(".")[0]
        if top in PACKAGES or top in sys.stdlib_module_names:
            continue
        needed.update(_normalise(d) for d in by_module.get(top, [top]))
        for prefix, dist in INDIRECT.items():
            if module == prefix or module.startswith(prefix + "."):
                needed.add(_normalise(dist))
    return needed


def test_every_import_is_declared() -> None:
    missing = _needed_distributions() - _declared_runtime() - _declared_optional()
    assert not missing, f"imported at run time but not in pyproject.toml's dependencies: {sorted(missing)}"


def test_nothing_declared_that_no_code_needs() -> None:
    unused = _declared_runtime() - _needed_distributions() - DECLARED_AHEAD
    assert not unused, f"declared in pyproject.toml's dependencies but imported by no package: {sorted(unused)}"
