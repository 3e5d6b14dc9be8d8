"""The command registry: every declared command is there, and a broken one fails loudly."""

from __future__ import annotations

import functools

import pytest

from dogzilla_gait import cli


def _subcommands(parser):
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices


def test_every_declared_command_is_registered():
    names = _subcommands(cli.build_parser())
    assert set(cli.COMMANDS) | {"bench"} == set(names)


def test_a_command_whose_module_is_missing_is_an_error_not_a_gap(monkeypatch):
    broken = dict(cli.COMMANDS, ghost=("dogzilla_gait.no_such_part", "gone", None))
    monkeypatch.setattr(cli, "COMMANDS", broken)
    with pytest.raises(ModuleNotFoundError, match="no_such_part"):
        cli.build_parser()


def test_emulate_is_handed_the_simulated_body_from_the_top():
    args = cli.build_parser().parse_args(["emulate", "--pty"])
    assert isinstance(args._run, functools.partial)
    assert args._run.keywords == {"sim_body": cli._sim_body}
