"""The files the package reads ship inside it: an install without the checkout finds them."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(out), str(ROOT)],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    return next(out.glob("dogzilla_gait-*.whl"))


def test_the_wheel_holds_the_shipped_gaits_and_the_model(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for shipped in ("thesis.json", "fast.json"):
        assert f"dogzilla_gait/policies/gaits/{shipped}" in names
    assert "dogzilla_gait/envs/assets/dogzilla/dogzilla.xml" in names


def test_configs_name_the_shipped_gaits_from_any_directory(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = (
        "from dogzilla_gait.policies.gait_file import load_gait_file\n"
        "g = load_gait_file('configs/gaits/fast.json')\n"
        "print(len(g.per_speed), g.params.period_s)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=elsewhere, capture_output=True, text=True,
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}, timeout=60,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert str(site) in subprocess.run(
        [sys.executable, "-c", "import dogzilla_gait; print(dogzilla_gait.__file__)"],
        cwd=elsewhere, capture_output=True, text=True, env={"PYTHONPATH": str(site)},
    ).stdout  # fmt: skip
    rows, period = result.stdout.split()
    assert int(rows) > 1 and float(period) > 0


def test_the_checkout_links_configs_gaits_to_the_shipped_files():
    for shipped in (ROOT / "dogzilla_gait" / "policies" / "gaits").glob("*.json"):
        link = ROOT / "configs" / "gaits" / shipped.name
        assert link.resolve() == shipped.resolve()
