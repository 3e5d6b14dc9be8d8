"""The report page in a real browser (headless Chromium): every file loads, the MP4 plays."""

from __future__ import annotations

import re
import subprocess

import pytest

from dogzilla_gait.evaluation import report as rep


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
