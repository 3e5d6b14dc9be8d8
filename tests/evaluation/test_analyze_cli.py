"""Subprocess smoke runs of the policies commands: ``analyze`` and ``bench ik``."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_cli import run

REPO = Path(__file__).resolve().parents[2]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def assert_clean_failure(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    for needle in needles:
        assert needle in proc.stderr


@pytest.fixture(scope="module")
def analyzed(tmp_path_factory):
    out = tmp_path_factory.mktemp("analyze") / "figs"
    proc = run("analyze", "--out", str(out), "--samples", "3000")
    return out, proc


def test_analyze_writes_the_figures_and_a_summary(analyzed):
    out, proc = analyzed
    assert proc.returncode == 0, proc.stderr
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 7
    for png in pngs:
        data = png.read_bytes()
        assert data[:8] == PNG_SIGNATURE and len(data) > 10_000, png.name
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["figures"].values()) == {p.name for p in pngs}
    assert summary["gait"]["beta"] == 0.75 and summary["sample_period_s"] == 0.034
    # numbers behind the figures, by hand for the thesis gait (h = 15 mm, Rx = 70 mm):
    # at Vx = Vz = 0.1 m/s, t_t = 0.3 + 0.7 s, T_C = 1.0/(1 - β), T_D = 4·1.0 + 0.7 s
    assert summary["period_discontinuous"]["T_D_at_0.1_0.1_s"] == pytest.approx(4.7)
    continuous = summary["period_continuous"]
    assert continuous["beta_0.75"]["T_C_at_0.1_0.1_s"] == pytest.approx(4.0)
    assert continuous["beta_0.5"]["T_C_at_0.1_0.1_s"] == pytest.approx(2.0)
    # Vx = Vz = 1 m/s, K = 30: v_D = 1/(5 + 8/30)
    assert summary["speed_discontinuous"]["v_D_K_30_mps"] == pytest.approx(
        1 / (5 + 8 / 30), abs=1e-6
    )
    assert summary["gait_diagram"]["phases"] == [0.0, 0.5, 0.75, 0.25]
    assert summary["gait_diagram"]["event_sequence"] == [4, 2, 3, 1]
    assert summary["gait_diagram"]["step_function_contacts_equal_indicators"] is True
    assert summary["stability"]["theoretical_lsm_m"] == 0.0  # eq. 14 at β = 3/4
    workspace = summary["workspace"]
    assert workspace["samples"] == 3000
    assert all(workspace["leg_limit_corners_within_joint_limits"].values())
    # the straight leg reaches L2 + L3 = 135 mm below the thigh joint at most
    assert workspace["extent_max_mm"][2] <= 135.0 + 1e-6
    assert str(out) in proc.stdout


def test_analyze_refuses_a_non_empty_directory_without_force(analyzed):
    out, _ = analyzed
    before = (out / "summary.json").read_bytes()
    proc = run("analyze", "--out", str(out), "--samples", "500")
    assert_clean_failure(proc, "not empty", "--force")
    assert (out / "summary.json").read_bytes() == before


def test_analyze_force_replaces_and_bad_inputs_fail_cleanly(tmp_path):
    out = tmp_path / "figs"
    out.mkdir()
    (out / "old.txt").write_text("x")
    proc = run("analyze", "--out", str(out), "--samples", "500", "--force")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "summary.json").read_text())["workspace"]["samples"] == 500
    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert_clean_failure(run("analyze", "--out", str(a_file)), "not a directory")
    missing = tmp_path / "missing.json"
    proc = run("analyze", "--out", str(tmp_path / "new"), "--gait", str(missing))
    assert_clean_failure(proc, "cannot read gait file")
    assert_clean_failure(run("analyze", "--out", str(tmp_path / "n2"), "--samples", "0"))


def test_bench_ik_prints_a_ratio(tmp_path):
    report = tmp_path / "bench.json"
    proc = run("bench", "ik", "--targets", "200", "--json", str(report))
    assert proc.returncode == 0, proc.stderr
    match = re.search(r"ratio vectorised / least squares: (\d+)x", proc.stdout)
    assert match, proc.stdout
    doc = json.loads(report.read_text())
    assert doc["targets"] == 200
    assert doc["ratio"] == pytest.approx(float(match.group(1)), abs=1.0)
    assert doc["worst_disagreement_rad"] < 1e-7 and doc["worst_disagreement_m"] < 1e-9
    assert doc["least_squares_unconverged"] == 0
    # an existing report is not overwritten silently
    assert_clean_failure(run("bench", "ik", "--targets", "4", "--json", str(report)), "exists")


@pytest.mark.parametrize(
    "args",
    [
        ("bench", "ik", "--targets", "0"),
        ("bench", "ik", "--targets", "many"),
        ("bench", "nothing"),
        ("analyze",),  # --out is required
    ],
)
def test_bad_invocations_exit_non_zero_without_a_traceback(args):
    assert_clean_failure(run(*args, timeout=60.0))


def test_policies_import_without_matplotlib_or_scipy():
    """The robot has neither: the modules must import and load them only when used."""
    code = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("matplotlib", "scipy"):
            raise ImportError("blocked " + name)
sys.meta_path.insert(0, Block())
import dogzilla_gait.commands.analyze, dogzilla_gait.evaluation.figures
import dogzilla_gait.evaluation.ik_numeric, dogzilla_gait.policies.gait_file
from dogzilla_gait.cli import build_parser
build_parser().parse_args(["analyze", "--out", "x"])
assert not any(m.split(".")[0] in ("matplotlib", "scipy") for m in sys.modules)
print("ok")
"""
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=str(REPO), capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
