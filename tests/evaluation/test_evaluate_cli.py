"""Subprocess runs of ``evaluate`` and ``export``: video, plots, JSON, report.html, errors."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from dogzilla_gait.envs.metrics import METRIC_KEYS
from dogzilla_gait.evaluation import report as rep
from dogzilla_gait.evaluation.video import read_video
from tests.evaluation.conftest import FPS, HEIGHT, WIDTH, cli, expected_frames, gait_file


def test_cli_video_decodes_with_the_right_count_and_size(made):
    root, _ = made
    for path in (root / "v.mp4", root / "rep" / rep.VIDEO_NAME):
        count, size, _ = read_video(path)
        assert size == (WIDTH, HEIGHT)
        assert count == expected_frames()
    gif = root / "rep" / rep.GIF_NAME
    assert gif.stat().st_size > 0


def test_cli_plots_are_non_empty_pictures(made):
    import imageio.v2 as imageio

    root, _ = made
    pngs = sorted((root / "rep").glob("*.png"))
    assert len(pngs) == 4
    for png in pngs:
        img = imageio.imread(png)
        assert img.shape[0] > 200 and img.shape[1] > 500
        assert img[..., :3].std() > 10  # not a blank canvas


def test_cli_json_has_the_fixed_gait_evaluator_keys(made):
    root, result = made
    doc = json.loads((root / "m.json").read_text())
    assert set(METRIC_KEYS) <= set(doc)
    assert doc["episodes"] == 1 and doc["target_speed_mps"] == pytest.approx(0.10)
    assert doc == json.loads((root / "rep" / rep.JSON_NAME).read_text())
    assert "speed m/s" in result.stdout  # the terminal table


def test_report_html_links_only_files_inside_the_folder(made):
    root, _ = made
    page = (root / "rep" / rep.HTML_NAME).read_text()
    links = re.findall(r"""(?:src|href)=['"]([^'"]+)['"]""", page)
    assert {rep.VIDEO_NAME, rep.GIF_NAME, rep.JSON_NAME} <= set(links)
    for link in links:
        assert "://" not in link and not link.startswith("/")
        assert (root / "rep" / link).is_file(), link
    assert "http" not in page
    assert not [p for p in root.iterdir() if p.name.startswith(".")]  # no temp dirs left


def test_cli_evaluate_run_dir_writes_its_report_into_the_run(run_dir, run_report):
    report_dir, result = run_report
    assert (report_dir / rep.HTML_NAME).is_file()
    count, size, _ = read_video(report_dir / rep.VIDEO_NAME)
    assert (count, size) == (expected_frames(), (WIDTH, HEIGHT))
    doc = json.loads((report_dir / rep.JSON_NAME).read_text())
    assert set(METRIC_KEYS) <= set(doc) and doc["run_dir"] == str(run_dir)
    assert doc["settings"]["render"] == {
        "width": WIDTH, "height": HEIGHT, "fps": pytest.approx(FPS), "quality": "full"
    }  # fmt: skip
    # The policy chose the parameters: their steady state is what training exported
    # (same deterministic episode, same averaging), computed by the train code.
    best = json.loads((run_dir / "best_gait.json").read_text())["per_speed"][0]
    for key in ("xs_mm", "xg_mm", "zm_mm", "beta"):
        assert doc["params"][key] == pytest.approx(best[key], abs=1e-3), key
    again = cli("evaluate", run_dir, "--cycles", 2, cwd=run_dir.parent)
    assert again.returncode != 0 and "exists already" in again.stderr


def test_cli_export_writes_a_gait_file_of_the_run(run_dir, tmp_path):
    from dogzilla_gait.policies.gait_file import load_gait_file, model_hash

    out = tmp_path / "gait.json"
    result = cli("export", run_dir, "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    gait = load_gait_file(out)
    assert gait.model_hash == model_hash()
    assert gait.sample_period_s == pytest.approx(0.02)  # the env's control period
    assert gait.speeds == [pytest.approx(0.1)]
    best = json.loads((run_dir / "best_gait.json").read_text())
    assert gait.to_dict()["per_speed"][0]["xs_mm"] == pytest.approx(best["per_speed"][0]["xs_mm"])
    again = cli("export", run_dir, "--out", out, cwd=tmp_path)
    assert again.returncode != 0 and "exists already" in again.stderr


def test_cli_corrupt_run_is_a_one_line_error(run_dir, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken, ignore=shutil.ignore_patterns("report"))
    for name in ("model.zip", "best_model.zip"):
        if (broken / name).exists():
            (broken / name).write_bytes(b"not a zip")
    # export loads the run through the same function (evaluation.subjects.load_trained_run).
    result = cli("evaluate", broken, "--json", "m.json", cwd=tmp_path)
    assert result.returncode != 0
    assert "corrupt" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "m.json").exists() and not (broken / "report").exists()


def test_cli_randomize_reports_what_is_kept(tmp_path):
    gait = gait_file(tmp_path)
    out = tmp_path / "r.json"
    result = cli(
        "evaluate", "--gait", gait, "--cycles", 3, "--episodes", 2, "--randomize",
        "--json", out, cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    doc = json.loads(out.read_text())
    assert set(METRIC_KEYS) <= set(doc)
    assert doc["condition"] == "randomised" and doc["episodes"] == 2
    assert doc["nominal"]["episodes"] == 1  # the nominal world is deterministic
    rob = doc["robustness"]
    assert rob["speed_kept"] == pytest.approx(
        doc["mean_speed_mps"] / doc["nominal"]["mean_speed_mps"]
    )
    assert doc["randomization_ranges"]["latency_s"] == [0.04, 0.1]
    assert "% kept" in result.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--gait", "missing.json"], "cannot read gait file"),
        (["--gait", "corrupt.json"], "not valid JSON"),
        (["no-such-run"], "does not exist"),
        (["some-run", "--gait", "gait.json"], "either a run directory or --gait"),
        (["--gait", "gait.json", "--json", "exists.json"], "exists already"),
        (["--gait", "gait.json", "--report", "exists-dir"], "exists already"),
        (["--gait", "gait.json", "--video", "v.avi"], "not an .mp4"),
        (["--gait", "gait.json", "--video", "v.mp4", "--video-size", "big"], "WIDTHxHEIGHT"),
        (["--gait", "gait.json", "--cycles", "0"], "at least 2 are needed"),
        (["--gait", "gait.json", "--cycles", "1"], "at least 2 are needed"),
        (["--gait", "gait.json", "--episodes", "0"], "at least 1"),
        (["--gait", "gait.json", "--target-speed", "-5"], "outside [0.0, 0.5] m/s"),
        (["--gait", "gait.json", "--target-speed", "nan"], "outside [0.0, 0.5] m/s"),
    ],
)
def test_cli_bad_input_is_a_one_line_error(tmp_path, args, message):
    gait_file(tmp_path)
    (tmp_path / "corrupt.json").write_text("{not json")
    (tmp_path / "exists.json").write_text("{}")
    (tmp_path / "exists-dir").mkdir()
    before = sorted(p.name for p in tmp_path.iterdir())
    result = cli("evaluate", *args, cwd=tmp_path)
    assert result.returncode != 0
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written
