"""One command layer: argparse stops at the command modules, library code takes typed values.

Every command of the registry lives in ``dogzilla_gait/commands/`` (the PC side) or in one
of the robot-side command modules (``deploy``, ``calibrate``, ``drive`` stay importable on the
Pi, which has no PC-side room). Only those modules, the registry and the argparse helpers
take an ``argparse.Namespace``; a library function that took one would tie it to a parser.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import List, Tuple

from dogzilla_gait import cli

PACKAGE = Path(__file__).resolve().parent.parent / "dogzilla_gait"
ROBOT_COMMAND_MODULES = (
    "deploy/commands/deploy.py",
    "deploy/commands/calibrate.py",
    "deploy/commands/drive.py",
)
PARSER_MODULES = ("cli.py", "arguments.py")


def _in_command_layer(rel: str) -> bool:
    return rel.startswith(("commands/", "deploy/commands/"))


def _module_file(dotted: str) -> str:
    """A registry module name (``.commands.fit``) as a path inside the package."""
    return dotted.lstrip(".").replace(".", "/") + ".py"


def _namespace_parameters(tree: ast.AST) -> List[Tuple[str, int]]:
    """``(function, line)`` of every function with a parameter annotated as a Namespace, or
    an unannotated parameter named ``args`` (how argparse's result is passed on)."""
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        arguments = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
        for arg in arguments:
            hint = ast.unparse(arg.annotation) if arg.annotation is not None else None
            if (hint is not None and "Namespace" in hint) or (hint is None and arg.arg == "args"):
                found.append((node.name, node.lineno))
                break
    return found


def test_every_command_lives_in_the_command_layer():
    registered = {**cli.COMMANDS, **{f"bench {k}": v for k, v in cli.BENCHES.items()}}
    outside = {
        name: module
        for name, (module, _, _) in registered.items()
        if not _in_command_layer(_module_file(module))
    }
    assert not outside, f"commands outside dogzilla_gait/commands/: {outside}"


def test_the_robot_side_commands_stay_in_robot_rooms():
    for name in ("deploy", "calibrate", "drive"):
        assert _module_file(cli.COMMANDS[name][0]) in ROBOT_COMMAND_MODULES, name


def test_no_library_function_takes_a_namespace():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if _in_command_layer(rel) or rel in PARSER_MODULES:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        offenders += [f"{rel}:{line} {name}" for name, line in _namespace_parameters(tree)]
    assert not offenders, "library functions taking a Namespace:\n" + "\n".join(offenders)


def test_the_namespace_check_sees_an_annotated_parameter():
    tree = ast.parse("import argparse\ndef run(args: argparse.Namespace) -> int:\n    return 0\n")
    assert _namespace_parameters(tree) == [("run", 2)]
    assert _namespace_parameters(ast.parse("def run(args):\n    return 0\n")) == [("run", 1)]
    assert _namespace_parameters(ast.parse("def run(args: int) -> int:\n    return 0\n")) == []
