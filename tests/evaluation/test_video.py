"""The video overlay and the MP4/GIF writer."""

from __future__ import annotations

import numpy as np
import pytest

from dogzilla_gait.evaluation.video import VideoWriter, overlay, read_video
from tests.evaluation.conftest import FPS, HEIGHT, WIDTH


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
