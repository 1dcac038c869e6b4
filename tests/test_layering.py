"""The layering rule of docs/architecture.md#layers: imports point down only.

``adaptive`` (numpy, scipy, clarabel) must import on a robot's computer without gymnasium or torch;
``freeflyer_env`` (gymnasium) must not need torch or the RL code in ``agents``.  Two checks:

* at run time, in a fresh interpreter: importing every module of a package leaves the forbidden
  packages out of ``sys.modules`` (this catches indirect imports through third-party code too);
* statically, an AST scan of every module (imports inside functions included, which the run-time
  check cannot see until the function runs).
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Package -> top-level packages that none of its modules may import (directly or indirectly).
FORBIDDEN = {
    "adaptive": ("gymnasium", "torch", "stable_baselines3", "freeflyer_env", "agents"),
    "freeflyer_env": ("torch", "stable_baselines3", "agents"),
}

#: Package -> first-party packages above it (the static scan).
UPWARD = {"adaptive": ("freeflyer_env", "agents"), "freeflyer_env": ("agents",)}

_IMPORT_ALL = """
import importlib, json, pkgutil, sys
package = importlib.import_module({package!r})
names = [package.__name__]
for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
    if info.name.rsplit(".", 1)[-1] == "__main__":  # runs a command line on import
        continue
    importlib.import_module(info.name)
    names.append(info.name)
loaded = sorted({{m.split(".")[0] for m in sys.modules}})
print(json.dumps({{"modules": names, "loaded": loaded}}))
"""


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _imported_top_level(path: Path) -> set[str]:
    """Top-level package names imported anywhere in the module (absolute imports only; a relative
    import stays inside its own package)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, (ast.Name, ast.Attribute))
            and (node.func.id if isinstance(node.func, ast.Name) else node.func.attr)
            in ("import_module", "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            names.add(node.args[0].value.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_importing_every_module_loads_no_upper_layer(package: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-c", _IMPORT_ALL.format(package=package)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(report["modules"]) > 1, report["modules"]  # the walk found the package's modules
    leaked = sorted(set(FORBIDDEN[package]) & set(report["loaded"]))
    assert leaked == [], f"importing {package} loaded {leaked}"


@pytest.mark.parametrize("package", sorted(UPWARD))
def test_no_module_imports_upward(package: str) -> None:
    paths = _modules(package)
    assert paths, package
    offenders = {
        str(path.relative_to(ROOT)): sorted(_imported_top_level(path) & set(UPWARD[package]))
        for path in paths
    }
    offenders = {name: found for name, found in offenders.items() if found}
    assert offenders == {}, f"modules of {package} import an upper layer: {offenders}"


def test_the_scan_sees_imports_inside_functions(tmp_path: Path) -> None:
    """The static scan is not fooled by a deferred import (the case the run-time check misses)."""
    module = tmp_path / "m.py"
    module.write_text(
        "import numpy as np\n"
        "from .sibling import x\n"
        "def f():\n"
        "    from agents.train import train\n"
        "    import freeflyer_env.envs\n"
        "    return importlib.import_module('torch.nn')\n",
        encoding="utf-8",
    )
    assert _imported_top_level(module) == {"numpy", "agents", "freeflyer_env", "torch"}
