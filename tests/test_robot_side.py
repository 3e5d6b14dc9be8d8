"""The robot side stays checked: every module of ``deploy/`` and ``policies/`` (and every
helper of the package they import) is under the Makefile's mypy and vermin paths, and
starts with ``from __future__ import annotations`` (Python 3.8 reads the annotations)."""

from __future__ import annotations

import ast
import shlex
from pathlib import Path
from typing import List, Set

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "dogzilla_gait"
ROBOT_ROOMS = ("deploy", "policies")


def robot_modules() -> List[Path]:
    return sorted(p for room in ROBOT_ROOMS for p in (PACKAGE / room).rglob("*.py"))


def lint_paths(tool: str) -> List[Path]:
    """The paths the Makefile's lint target hands ``tool`` (mypy or vermin)."""
    lines = (REPO / "Makefile").read_text(encoding="utf-8").splitlines()
    start = lines.index("lint: setup")
    for line in lines[start + 1 :]:
        if not line.startswith("\t"):
            break
        if line.strip().startswith("#"):
            continue
        words = shlex.split(line.strip())
        if any(Path(w).name == tool for w in words) or tool in words:
            return [REPO / w for w in words if w.startswith("dogzilla_gait")]
    raise AssertionError(f"the Makefile's lint target runs no {tool}")


def covered(module: Path, paths: List[Path]) -> bool:
    return any(module == p or p in module.parents for p in paths)


def imported_helpers(module: Path) -> Set[Path]:
    """The package's modules outside the robot rooms that ``module`` imports (imports
    inside functions included)."""
    found: Set[Path] = set()
    for node in ast.walk(ast.parse(module.read_text(encoding="utf-8"))):
        names: List[str] = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] != "dogzilla_gait" or len(parts) < 2 or parts[1] in ROBOT_ROOMS:
                continue
            target = PACKAGE.joinpath(*parts[1:])
            found.add(target if target.is_dir() else target.with_suffix(".py"))
    return found


def has_future_annotations(module: Path) -> bool:
    tree = ast.parse(module.read_text(encoding="utf-8"))
    return any(
        isinstance(node, ast.ImportFrom)
        and node.module == "__future__"
        and any(alias.name == "annotations" for alias in node.names)
        for node in tree.body
    )


def test_the_robot_rooms_hold_modules():
    names = {p.relative_to(PACKAGE).as_posix() for p in robot_modules()}
    assert "deploy/wire/protocol.py" in names and "policies/kinematics.py" in names


@pytest.mark.parametrize("tool", ["mypy", "vermin"])
def test_every_robot_module_is_under_the_lint_paths(tool):
    paths = lint_paths(tool)
    missing = [p.relative_to(REPO) for p in robot_modules() if not covered(p, paths)]
    assert not missing, f"the Makefile's {tool} line does not cover {missing}"


def test_every_helper_the_robot_side_imports_is_kept_to_python_3_8():
    paths = lint_paths("vermin")
    helpers = set().union(*(imported_helpers(p) for p in robot_modules()))
    assert helpers, "the robot side imports no helper (errors.py at least)"
    missing = sorted(str(p.relative_to(REPO)) for p in helpers if not covered(p, paths))
    assert not missing, f"the Makefile's vermin line does not cover {missing}"
    lacking = sorted(str(p.relative_to(REPO)) for p in helpers if not has_future_annotations(p))
    assert not lacking, f"no `from __future__ import annotations` in {lacking}"


def test_every_robot_module_has_future_annotations():
    lacking = [p.relative_to(REPO) for p in robot_modules() if not has_future_annotations(p)]
    assert not lacking, f"no `from __future__ import annotations` in {lacking}"
