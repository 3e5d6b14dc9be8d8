"""Headless evaluation report: trace math, video, plots, report.html, the evaluate CLI.

Rendering is offscreen (``MUJOCO_GL=egl``, set here and in tests/conftest.py). Everything
runs tiny: 160x120 frames, two cycles of a 0.4 s gait.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from dogzilla_gait.envs.evaluate import METRIC_KEYS  # noqa: E402
from dogzilla_gait.evaluation import report as rep  # noqa: E402
from dogzilla_gait.evaluation.trace import (  # noqa: E402
    feet_in_leg_frame,
    planned_leg_targets,
    quat_to_matrix,
    trailing_mean,
)
from dogzilla_gait.evaluation.video import VideoWriter, overlay, read_video  # noqa: E402
from dogzilla_gait.policies.gait import GaitParams  # noqa: E402
from dogzilla_gait.policies.gait_file import GaitFile, save_gait_file  # noqa: E402
from dogzilla_gait.policies.kinematics import body_to_leg_frame, foot_positions  # noqa: E402

WIDTH, HEIGHT = 160, 120
CYCLES = 2
PERIOD_S = 0.4
FPS = 30.0
ENV = dict(os.environ, MUJOCO_GL="egl")


# ---------------------------------------------------------------------------------------
# Pure functions
# ---------------------------------------------------------------------------------------
def test_quat_to_matrix_matches_mujoco():
    rng = np.random.default_rng(0)
    quats = rng.normal(size=(20, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    ours = quat_to_matrix(quats)
    for q, r in zip(quats, ours):
        ref = np.zeros(9)
        mujoco.mju_quat2Mat(ref, q)
        np.testing.assert_allclose(r, ref.reshape(3, 3), atol=1e-12)


def test_measured_feet_equal_forward_kinematics_on_a_tilted_base():
    """Sensors + base pose give the FK of the joint angles, whatever the base pose."""
    from dogzilla_gait.envs import constants as C
    from dogzilla_gait.envs.model import load_model

    model = load_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    q = rng.uniform(-0.3, 0.3, size=12)
    data.qpos[:3] = [0.3, -0.2, 0.4]
    quat = rng.normal(size=4)
    data.qpos[3:7] = quat / np.linalg.norm(quat)
    data.qpos[7:] = q
    mujoco.mj_forward(model, data)
    sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) for s in C.FOOT_SITES]
    measured = feet_in_leg_frame(
        data.site_xpos[sites][None], data.qpos[None, :3], data.qpos[None, 3:7]
    )[0]
    expected = body_to_leg_frame(foot_positions(q.reshape(4, 3)))
    np.testing.assert_allclose(measured, expected, atol=1e-6)


def test_trailing_mean_against_a_loop():
    rng = np.random.default_rng(2)
    v = rng.normal(size=50)
    w = rng.integers(1, 12, size=50)
    naive = [v[max(0, i - w[i] + 1) : i + 1].mean() for i in range(50)]
    np.testing.assert_allclose(trailing_mean(v, w), naive)


def test_planned_targets_are_held_for_the_control_period():
    params = GaitParams(period_s=PERIOD_S)
    feet, support = planned_leg_targets(params, n_steps=200, dt_s=0.002, control_period_s=0.02)
    assert feet.shape == (200, 4, 3) and support.shape == (200, 4)
    blocks = feet.reshape(20, 10, 4, 3)  # 10 physics steps per 20 ms target
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 10, axis=1))
    # Duty factor 0.75: each foot is planned on the ground for 3/4 of the cycle.
    np.testing.assert_allclose(support.mean(axis=0), 0.75, atol=0.06)


def test_robustness_ratios():
    nominal = {"mean_speed_mps": 0.10, "stability_margin_mean_m": 0.020}
    randomised = {
        "mean_speed_mps": 0.08,
        "stability_margin_mean_m": 0.015,
        "falls": 1,
        "episodes": 4,
    }
    rob = rep.robustness(nominal, randomised)
    assert rob["speed_kept"] == pytest.approx(0.8)
    assert rob["margin_kept"] == pytest.approx(0.75)
    assert rob["margin_change_m"] == pytest.approx(-0.005)
    assert (rob["falls"], rob["episodes"]) == (1, 4)
    unstable = rep.robustness(dict(nominal, stability_margin_mean_m=-0.01), randomised)
    assert unstable["margin_kept"] is None  # no ratio of a negative margin


def test_replace_dir_swaps_in_the_new_folder_and_leaves_nothing_else(tmp_path):
    old = tmp_path / "rep"
    old.mkdir()
    (old / "stale.png").write_text("old")
    new = rep.make_work_dir(old, None)
    (new / "report.html").write_text("new")
    rep.replace_dir(new, old)
    assert [p.name for p in old.iterdir()] == ["report.html"]
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]


# ---------------------------------------------------------------------------------------
# Video
# ---------------------------------------------------------------------------------------
def test_overlay_draws_text_and_gauge_only_where_expected():
    frame = np.full((HEIGHT, WIDTH, 3), 128, dtype=np.uint8)
    out = overlay(frame, ["target 0.100 m/s", "speed  0.050 m/s"], 0.05, 0.10)
    assert out.shape == frame.shape and out.dtype == np.uint8
    changed = np.any(out != frame, axis=-1)
    assert changed[:20, :100].mean() > 0.3  # the text box at the top left
    assert not changed[40:90, :].any()  # the middle of the picture is untouched
    bottom = out[-8:, :, :]
    amber = np.all(np.abs(bottom.astype(int) - [240, 170, 40]) < 2, axis=-1)
    assert amber.any()  # half the target speed: amber bar


def test_video_writer_round_trip(tmp_path):
    frames = [np.full((HEIGHT, WIDTH, 3), 10 * i, dtype=np.uint8) for i in range(9)]
    writer = VideoWriter(tmp_path / "v.mp4", fps=FPS, gif_path=tmp_path / "v.gif")
    for f in frames:
        writer.append(f)
    writer.close()
    count, size, fps = read_video(tmp_path / "v.mp4")
    assert (count, size) == (9, (WIDTH, HEIGHT))
    assert fps == pytest.approx(FPS, rel=0.01)
    assert (tmp_path / "v.gif").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.gif", "v.mp4"]  # no temp left


# ---------------------------------------------------------------------------------------
# The CLI, once, into a report folder (shared by the tests below)
# ---------------------------------------------------------------------------------------
def _gait_file(directory: Path) -> Path:
    gait = GaitFile(
        params=GaitParams(period_s=PERIOD_S, xs_mm=-15.0, xg_mm=15.0),
        sample_period_s=0.02,
        target_speed_mps=0.10,
        source="test",
    )
    return save_gait_file(directory / "gait.json", gait)


def _cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", *map(str, args)],
        cwd=cwd,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    gait = _gait_file(root)
    result = _cli(
        "evaluate",
        "--gait",
        gait,
        "--cycles",
        CYCLES,
        "--report",
        root / "rep",
        "--video",
        root / "v.mp4",
        "--json",
        root / "m.json",
        "--video-size",
        f"{WIDTH}x{HEIGHT}",
        cwd=root,
    )
    assert result.returncode == 0, result.stderr
    return root, result


def _expected_frames() -> int:
    steps = int(round(PERIOD_S / 0.002))
    stride = int(round(1.0 / (FPS * 0.002)))
    return CYCLES * len(range(0, steps, stride))


def test_cli_video_decodes_with_the_right_count_and_size(made):
    root, _ = made
    for path in (root / "v.mp4", root / "rep" / rep.VIDEO_NAME):
        count, size, _ = read_video(path)
        assert size == (WIDTH, HEIGHT)
        assert count == _expected_frames()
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


# ---------------------------------------------------------------------------------------
# A trained run (tiny: 16 PPO steps), evaluated and exported
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    pytest.importorskip("stable_baselines3", reason="needs the train extra")
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train import ppo

    overrides = [
        "ppo.n_timesteps=16", "ppo.n_envs=1", "ppo.vec_env=dummy", "ppo.n_steps=16",
        "ppo.batch_size=8", "ppo.n_epochs=1", "eval_freq_timesteps=100000",
        f"env.period_s={PERIOD_S}", f"env.max_cycles={CYCLES}", "eval.target_speeds_mps=[0.1]",
        f"eval.cycles={CYCLES}", f"gait_export.cycles={CYCLES}", "gait_export.average_last=1",
    ]  # fmt: skip
    config = train_config.load(train_config.TrainConfig, None, overrides)
    run = tmp_path_factory.mktemp("runs") / "tiny"
    record = ppo.train(config, run, command="test", progress=False, evaluate_during=False)
    assert record["status"] == "finished"
    return run


@pytest.fixture(scope="module")
def run_report(run_dir):
    result = _cli(
        "evaluate", run_dir, "--cycles", CYCLES, "--target-speed", 0.1,
        "--video-size", f"{WIDTH}x{HEIGHT}", cwd=run_dir.parent,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    return run_dir / "report", result


def test_cli_evaluate_run_dir_writes_its_report_into_the_run(run_dir, run_report):
    report_dir, result = run_report
    assert (report_dir / rep.HTML_NAME).is_file()
    count, size, _ = read_video(report_dir / rep.VIDEO_NAME)
    assert (count, size) == (_expected_frames(), (WIDTH, HEIGHT))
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
    again = _cli("evaluate", run_dir, "--cycles", 2, cwd=run_dir.parent)
    assert again.returncode != 0 and "exists already" in again.stderr


def test_cli_export_writes_a_gait_file_of_the_run(run_dir, tmp_path):
    from dogzilla_gait.policies.gait_file import load_gait_file, model_hash

    out = tmp_path / "gait.json"
    result = _cli("export", run_dir, "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    gait = load_gait_file(out)
    assert gait.model_hash == model_hash()
    assert gait.sample_period_s == pytest.approx(0.02)  # the env's control period
    assert gait.speeds == [pytest.approx(0.1)]
    best = json.loads((run_dir / "best_gait.json").read_text())
    assert gait.to_dict()["per_speed"][0]["xs_mm"] == pytest.approx(best["per_speed"][0]["xs_mm"])
    again = _cli("export", run_dir, "--out", out, cwd=tmp_path)
    assert again.returncode != 0 and "exists already" in again.stderr


def test_cli_corrupt_run_is_a_one_line_error(run_dir, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken, ignore=shutil.ignore_patterns("report"))
    for name in ("model.zip", "best_model.zip"):
        if (broken / name).exists():
            (broken / name).write_bytes(b"not a zip")
    # export loads the run through the same function (commands.load_trained_run).
    result = _cli("evaluate", broken, "--json", "m.json", cwd=tmp_path)
    assert result.returncode != 0
    assert "corrupt" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "m.json").exists() and not (broken / "report").exists()


# ---------------------------------------------------------------------------------------
# The page in a real browser
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def chromium() -> str:
    """Debian's Chromium, installed by the test when missing (skips only without apt-get)."""
    from tests.debian import find_or_install

    path, why = find_or_install("chromium", "chromium", "chromium-browser")
    if path is None:
        pytest.skip(f"needs Chromium, which could not be installed here ({why})")
    return path


@pytest.mark.parametrize("which", ["gait", "run"])
def test_report_opens_in_headless_chromium(which, request, tmp_path, chromium):
    if which == "gait":
        root, _ = request.getfixturevalue("made")
        folder = root / "rep"
    else:
        folder, _ = request.getfixturevalue("run_report")
    url = (folder / rep.HTML_NAME).resolve().as_uri()
    common = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--mute-audio"]
    dom = subprocess.run(
        [*common, "--enable-logging=stderr", "--virtual-time-budget=5000", "--dump-dom", url],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert "data-broken" not in dom.stdout, "a file of the report did not load"
    assert re.search(r"<video[^>]*data-ok=\"1\"", dom.stdout), "the MP4 did not decode"
    console = [line for line in dom.stderr.splitlines() if "CONSOLE" in line]
    assert not console, console
    shot = tmp_path / "page.png"
    subprocess.run(
        [*common, f"--screenshot={shot}", "--window-size=1200,2400", url],
        capture_output=True,
        timeout=120,
        check=True,
    )
    assert shot.stat().st_size > 20_000


# ---------------------------------------------------------------------------------------
# Randomised worlds and bad input
# ---------------------------------------------------------------------------------------
def test_cli_randomize_reports_what_is_kept(tmp_path):
    gait = _gait_file(tmp_path)
    out = tmp_path / "r.json"
    result = _cli(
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
    _gait_file(tmp_path)
    (tmp_path / "corrupt.json").write_text("{not json")
    (tmp_path / "exists.json").write_text("{}")
    (tmp_path / "exists-dir").mkdir()
    before = sorted(p.name for p in tmp_path.iterdir())
    result = _cli("evaluate", *args, cwd=tmp_path)
    assert result.returncode != 0
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written
