"""Functions hold one step: none in the package is longer than MAX_LINES.

A function is counted from its ``def`` line to its last line, docstring and nested
functions included. A longer one is split by what it does (checks, setup, the loop, the
report) into named helpers, not cut at a line count.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Dict, FrozenSet, Tuple

PACKAGE = Path(__file__).resolve().parent.parent / "dogzilla_gait"
MAX_LINES = 80

# (path relative to the package's parent, function name) of functions still being split
# by other work; each entry must still be over MAX_LINES (the test below fails once it is
# not), so this list only shrinks. Empty: every function is within the limit.
PENDING: FrozenSet[Tuple[str, str]] = frozenset()


def function_lengths() -> Dict[Tuple[str, str], int]:
    """``{(path, qualified name): lines}`` of every function in the package."""
    lengths: Dict[Tuple[str, str], int] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        _collect(tree, "", rel, lengths)
    return lengths


def _collect(node: ast.AST, prefix: str, rel: str, lengths: Dict[Tuple[str, str], int]) -> None:
    """Add the functions under ``node`` with their names qualified by class and function."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            name = prefix + child.name
            if not isinstance(child, ast.ClassDef):
                assert child.end_lineno is not None
                lengths[(rel, name)] = child.end_lineno - child.lineno + 1
            _collect(child, name + ".", rel, lengths)
        else:
            _collect(child, prefix, rel, lengths)


def test_no_function_is_longer_than_the_limit() -> None:
    too_long = {
        key: n for key, n in function_lengths().items() if n > MAX_LINES and key not in PENDING
    }
    assert not too_long, f"functions over {MAX_LINES} lines (split them by step): " + ", ".join(
        f"{path}::{name} ({n})" for (path, name), n in sorted(too_long.items())
    )


def test_pending_functions_are_still_too_long() -> None:
    lengths = function_lengths()
    done = sorted(key for key in PENDING if lengths.get(key, 0) <= MAX_LINES)
    assert not done, "now within the limit (or gone), drop from PENDING: " + ", ".join(
        f"{path}::{name}" for path, name in done
    )
