"""The CLI entry point as a new user meets it: missing extras, closed pipes, wording."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path
from typing import Dict, Set

import pytest
import tomllib

from dogzilla_gait import cli
from tests import blocking

REPO = Path(__file__).resolve().parents[1]
THESIS_GAIT = REPO / "configs" / "gaits" / "thesis.json"
# Needed only for their own URL scheme; the storage says which one is missing.
DB_DRIVERS = {"psycopg", "psycopg2-binary"}


def run(*args: str, env=None, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", *args],
        cwd=str(REPO),
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def _key(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def pyproject_extras() -> Dict[str, Set[str]]:
    """extra -> the distributions pyproject.toml lists in it (normalised names)."""
    doc = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    return {
        extra: {_key(re.split(r"[\[<>=!~ ;]", req)[0]) for req in reqs}
        for extra, reqs in doc["project"]["optional-dependencies"].items()
    }


def modules_of(distributions: Set[str]) -> Set[str]:
    """The top-level modules the installed ``distributions`` provide."""
    found = set()
    for module, dists in importlib.metadata.packages_distributions().items():
        if not module.startswith("_") and any(_key(d) in distributions for d in dists):
            found.add(module)
    return found


def test_the_extra_table_follows_pyproject():
    extras = pyproject_extras()
    for extra, modules in cli.EXTRA_MODULES.items():
        allowed = set(extras[extra]).union(*(extras[e] for e in cli.INCLUDED_EXTRAS.get(extra, ())))
        for module in modules:
            dists = {_key(d) for d in importlib.metadata.packages_distributions()[module]}
            assert dists & allowed, f"{module} is not installed by the {extra} extra"
    for extra in ("sim", "train"):
        own = extras[extra] - {"dogzilla-gait"} - DB_DRIVERS
        covered = set(cli.EXTRA_MODULES[extra]).union(
            *(cli.EXTRA_MODULES[e] for e in cli.INCLUDED_EXTRAS.get(extra, ()))
        )
        for dist in own:
            assert modules_of({dist}) & covered, f"{dist} of the {extra} extra is not checked"


# (command line, the extra it names); OUT is a folder that must not appear.
NEEDS = [
    (["analyze", "--out", "OUT"], "sim"),
    (["evaluate", "--gait", str(THESIS_GAIT), "--report", "OUT"], "sim"),
    (["evaluate", "OUT_PARENT"], "sim"),
    (["bench", "env"], "sim"),
    (["train", "--config", "configs/quickstart.yaml", "--out", "OUT"], "train"),
    (["search", "--config", "configs/search.yaml", "--out", "OUT"], "train"),
    (["tune", "--config", "configs/tune.yaml", "--out", "OUT"], "train"),
    (["study", "show", "--storage", "sqlite:///OUT/x.db", "--study", "s"], "train"),
    (["export", "OUT_PARENT", "--out", "OUT/gait.json"], "train"),
    (["bench", "optimizers", "--out", "OUT"], "train"),
    (["bench", "ik"], "sim"),
]


@pytest.fixture(scope="module")
def robot_install(tmp_path_factory):
    """An environment without any extra: what ``pip install .`` gives on the robot."""
    extras = pyproject_extras()
    lacks = modules_of(extras["sim"] | extras["train"] | extras["dev"]) - {"dogzilla_gait"}
    assert {"mujoco", "torch", "optuna", "matplotlib", "scipy"} <= lacks
    return blocking.blocked_env(tmp_path_factory.mktemp("robot"), lacks)


@pytest.mark.parametrize("argv, extra", NEEDS, ids=[" ".join(a[:2]) for a, _ in NEEDS])
def test_a_command_without_its_extra_names_it_in_one_line(robot_install, tmp_path, argv, extra):
    out = tmp_path / "out"
    args = [a.replace("OUT_PARENT", str(tmp_path)).replace("OUT", str(out)) for a in argv]
    result = run(*args, env=robot_install)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    error, fix = result.stderr.strip().splitlines()
    command = " ".join(argv[:2]) if argv[0] == "bench" else argv[0]
    assert error.startswith(f"dogzilla-gait: error: {command} needs the '{extra}' extra")
    assert fix == f"  fix: in the project checkout: pip install '.[{extra}]'"
    assert not out.exists()


def test_training_without_the_train_extra_names_train_not_sim(tmp_path):
    env = blocking.blocked_env(tmp_path, ("stable_baselines3", "torch"))
    out = tmp_path / "o"
    result = run("train", "--config", "configs/quickstart.yaml", "--out", str(out), env=env)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "train needs the 'train' extra" in result.stderr
    assert "stable_baselines3" in result.stderr and not out.exists()


def test_the_deploy_path_needs_no_extra(robot_install):
    result = run("deploy", str(THESIS_GAIT), "--dry-run", "--duration", "0.1", env=robot_install)
    assert result.returncode == 0, result.stderr
    assert "port not opened" in result.stdout


def test_a_missing_module_found_late_still_names_its_extra(monkeypatch, capsys):
    """An import deeper than the up-front check (a flag's path) gets the same one line."""
    import dogzilla_gait.commands.emulate as commands

    def run_emulate(args, **handed_in):
        raise ModuleNotFoundError("No module named 'mujoco'", name="mujoco")

    monkeypatch.setattr(commands, "run_emulate", run_emulate)
    assert cli.main(["emulate"]) == 2
    err = capsys.readouterr().err
    assert "emulate needs the 'sim' extra" in err and "pip install '.[sim]'" in err


def test_a_missing_module_of_no_extra_is_a_bug_with_its_traceback(monkeypatch):
    import dogzilla_gait.commands.emulate as commands

    def run_emulate(args, **handed_in):
        raise ModuleNotFoundError("No module named 'nowhere'", name="nowhere")

    monkeypatch.setattr(commands, "run_emulate", run_emulate)
    with pytest.raises(ModuleNotFoundError):
        cli.main(["emulate"])


def test_output_into_a_closed_pipe_ends_quietly():
    """`deploy --dry-run | head -3`: the reader stops, the command exits 0, no traceback."""
    command = (
        f"set -o pipefail; {sys.executable} -m dogzilla_gait deploy {THESIS_GAIT} --dry-run"
        " --duration 5 | head -n 3"
    )
    result = subprocess.run(
        ["bash", "-c", command], cwd=str(REPO), capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr  # pipefail: this is the CLI's own status
    assert len(result.stdout.splitlines()) == 3
    assert "Traceback" not in result.stderr and "Error" not in result.stderr


def test_output_into_a_pipe_closed_before_the_first_byte_ends_quietly():
    import os

    read_end, write_end = os.pipe()
    os.close(read_end)  # nobody will ever read
    try:
        result = subprocess.run(
            [sys.executable, "-m", "dogzilla_gait", "deploy", str(THESIS_GAIT), "--dry-run"],
            cwd=str(REPO),
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write_end)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr and "Error" not in result.stderr


def test_evaluate_of_a_folder_that_is_no_run_says_so(tmp_path):
    result = run("evaluate", str(tmp_path))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    error, fix = result.stderr.strip().splitlines()
    assert error == (
        f"dogzilla-gait: error: {tmp_path} has no run.json or config.yaml: not a run directory"
    )
    assert "--gait FILE.json" in fix and "damaged" not in result.stderr
    assert list(tmp_path.iterdir()) == []  # no report folder in it either


def test_evaluate_of_a_damaged_run_says_damaged(tmp_path):
    (tmp_path / "config.yaml").write_text("ppo: [not, a, mapping\n")
    (tmp_path / "run.json").write_text("{}")
    result = run("evaluate", str(tmp_path), "--no-report")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "not a run directory" not in result.stderr
    assert "damaged" in result.stderr or "re-run training" in result.stderr


TRACKER_WORDS = re.compile(r"\b(issues?\s*#?\d+|the issue|tracker)\b", re.IGNORECASE)


def test_nothing_a_user_reads_speaks_of_the_tracker():
    files = [REPO / "README.md", REPO / "Makefile", REPO / "pyproject.toml"]
    for folder in (REPO / "dogzilla_gait", REPO / "configs"):
        files += [p for p in folder.rglob("*") if p.is_file() and p.suffix != ".pyc"]
    found = []
    for path in files:
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue  # binary assets (meshes)
        for number, line in enumerate(text.splitlines(), 1):
            if TRACKER_WORDS.search(line):
                found.append(f"{path.relative_to(REPO)}:{number}: {line.strip()}")
    assert not found, "\n".join(found)


def readme_commands() -> Set[str]:
    """Every ``dogzilla-gait ...`` command the README shows, in code blocks or inline."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    found = set()
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.splitlines():
            line = line.split("  #")[0].strip().rstrip("&").strip()
            if re.match(r"(nice )?dogzilla-gait \w", line):
                found.add(line)
    for inline in re.findall(r"`((?:nice )?dogzilla-gait \w[^`]*)`", text.replace("\n", " ")):
        found.add(inline)
    return found


def subcommand_parser(parser, argv):
    """The argparse parser of ``argv``'s sub-command (``bench``/``study`` take one more word)."""
    choices = parser._subparsers._group_actions[0].choices
    sub = choices[argv[0]]
    if argv[0] == "bench":
        sub = sub._subparsers._group_actions[0].choices[argv[1]]
    return sub


def test_every_command_the_readme_shows_parses():
    """Concrete commands parse as written; a synopsis names only options that exist."""
    import shlex

    parser = cli.build_parser()
    commands = readme_commands()
    assert len(commands) > 20
    for line in commands:
        argv = shlex.split(line.removeprefix("nice "))[1:]
        if any(c in line for c in "[]|"):  # a synopsis, not a command to paste
            known = set(subcommand_parser(parser, argv)._option_string_actions)
            flags = set(re.findall(r"(--[a-z-]+)", line))
            assert flags <= known, f"{line}: {flags - known}"
        else:
            parser.parse_args(argv)  # an unknown option exits, failing the test
