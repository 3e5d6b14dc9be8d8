"""``evaluate --command`` / ``--path``: a steering table walked in simulation."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TABLE = "configs/gaits/steer.json"


def evaluate(*args):
    return subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", "evaluate", *args],
        capture_output=True, text=True, timeout=300, cwd=str(ROOT),
    )  # fmt: skip


def test_a_path_is_walked_segment_by_segment_and_drawn(tmp_path):
    path = tmp_path / "path.json"
    path.write_text(json.dumps([{"vx": 0.1, "duration_s": 1.2},
                                {"yaw_rate": 0.75, "duration_s": 1.2}]))  # fmt: skip
    out, figure = tmp_path / "walk.json", tmp_path / "walk.png"
    result = evaluate("--gait", TABLE, "--path", str(path), "--json", str(out),
                      "--figure", str(figure))  # fmt: skip
    assert result.returncode == 0, result.stderr
    doc = json.loads(out.read_text())
    commanded, walked = doc["commanded"], doc["walked"]
    assert len(commanded) == len(walked) == 1 + sum(s["cycles"] for s in doc["segments"])
    # the commanded path, written out from the start pose: 0.1 m/s straight along the
    # start heading, then a turn in place at 0.75 rad/s where the straight ended
    _, x0, y0, yaw0 = commanded[0]
    assert (x0, y0, yaw0) == tuple(walked[0][1:])
    n_straight = doc["segments"][0]["cycles"]
    t_straight = commanded[n_straight][0]
    ahead = 0.1 * t_straight
    c, s = math.cos(math.radians(yaw0)), math.sin(math.radians(yaw0))
    assert commanded[n_straight][1:3] == pytest.approx([x0 + ahead * c, y0 + ahead * s], abs=1e-9)
    assert commanded[-1][1:3] == pytest.approx(commanded[n_straight][1:3], abs=1e-9)
    turn_s = commanded[-1][0] - t_straight
    assert commanded[-1][3] == pytest.approx(yaw0 + math.degrees(0.75 * turn_s), abs=1e-6)
    # the walk moved forward, then turned left (MuJoCo's own base pose)
    assert walked[n_straight][1] > 0.05 and walked[-1][3] - walked[n_straight][3] > 20
    assert doc["falls"] == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "from the commanded end" in result.stdout


@pytest.mark.parametrize(
    "args, says",
    [
        (("--gait", TABLE, "--command", "0.1,zero,0"), "is not VX,VY,WZ"),
        (("--gait", TABLE, "--command", "0.9,0,0"), "outside the table's range"),
        (("--gait", "configs/gaits/thesis.json", "--command", "0.1,0,0"), "forward gait"),
        (("--gait", TABLE, "--command", "0.1,0,0", "--figure", "walk.jpg"), "not a .png"),
    ],
)
def test_bad_steering_input_is_one_line_and_writes_nothing(tmp_path, args, says):
    out = tmp_path / "walk.json"
    result = evaluate(*args, "--json", str(out))
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert says in result.stderr and not out.exists()


@pytest.fixture(scope="module")
def steering_report(tmp_path_factory):
    """One ``evaluate --command --report --json`` run: (report folder, --json file, result)."""
    root = tmp_path_factory.mktemp("steering")
    report, out = root / "report", root / "walk.json"
    result = evaluate("--gait", TABLE, "--command", "0.1,0,0.5", "--duration", "2.4",
                      "--report", str(report), "--json", str(out))  # fmt: skip
    assert result.returncode == 0, result.stderr
    return report, out, result


def test_the_report_draws_the_walked_path_over_the_commanded_one(steering_report):
    """``--report``: report.html with the path figure and its numbers, beside the JSON."""
    import matplotlib.image

    report, out, result = steering_report
    page = (report / "report.html").read_text()
    assert '<img src="path.png"' in page and "over the commanded one" in page
    png = report / "path.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pixels = matplotlib.image.imread(png)
    assert pixels.shape[0] > 300 and pixels.shape[1] > 300 and pixels.std() > 0.05
    # its numbers are the walk's (the JSON beside it, and --json, hold the same walk)
    doc = json.loads((report / "evaluation.json").read_text())
    assert doc == json.loads(out.read_text())
    assert f"<td>{doc['end_position_error_m']:.3f} m</td>" in page
    assert f"<td>{doc['end_heading_error_deg']:+.1f} deg</td>" in page
    assert f"<td>{doc['path_error_max_m']:.3f} m</td>" in page
    # one segment, an arc: 0.1 m/s and 0.5 rad/s for whole cycles of about 2.4 s
    cycles = doc["segments"][0]["cycles"]
    end = doc["commanded"][-1]
    assert f"<td>0.1</td><td>0</td><td>0.5</td><td>{cycles}</td>" in page
    assert f"<td>{end[1]:+.3f}, {end[2]:+.3f}</td>" in page  # away from 0: no -0.000 here
    assert math.degrees(0.5 * end[0]) == pytest.approx(end[3] - doc["commanded"][0][3])
    assert f"wrote {report / 'report.html'}" in result.stdout


def test_a_steering_report_is_not_overwritten_silently(steering_report):
    report, _, _ = steering_report
    again = evaluate("--gait", TABLE, "--command", "0.1,0,0", "--report", str(report))
    assert again.returncode != 0 and "exists already" in again.stderr
    assert "walked" not in again.stdout  # refused before the walk


def test_the_steering_report_opens_in_headless_chromium(steering_report, chromium):
    report, _, _ = steering_report
    dom = subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr",
         "--virtual-time-budget=3000", "--dump-dom", (report / "report.html").resolve().as_uri()],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert "<h2>Segments</h2>" in dom.stdout
    assert "data-broken" not in dom.stdout, "the path figure did not load"
