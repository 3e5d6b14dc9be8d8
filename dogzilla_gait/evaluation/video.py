"""Videos of evaluated episodes: text and a speed gauge drawn into the frames, MP4 and GIF.

Text is rasterised with the FreeType font engine that ships inside matplotlib (DejaVu Sans
Mono), so nothing is downloaded and no window system is needed. Frames come from the env's
offscreen renderer (``MUJOCO_GL=egl``).
"""

from __future__ import annotations

import functools
import os
import tempfile
from pathlib import Path
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np

from dogzilla_gait.atomic import atomic_path
from dogzilla_gait.errors import ArtifactError

PathLike = Union[str, Path]
# A speed within this fraction of the target draws the gauge green, else amber.
ON_TARGET_FRACTION = 0.2
GREEN = np.array([80, 200, 120], dtype=np.uint8)
AMBER = np.array([240, 170, 40], dtype=np.uint8)
WHITE = np.array([255, 255, 255], dtype=np.uint8)


# ---------------------------------------------------------------------------------------
# Drawing into numpy frames
# ---------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _font(size_px: int) -> Any:
    from matplotlib import font_manager, ft2font

    path = font_manager.findfont(
        font_manager.FontProperties(family="DejaVu Sans Mono", weight="bold"),
        fallback_to_default=True,
    )
    font = ft2font.FT2Font(path)
    font.set_size(size_px, 72)  # at 72 dpi one point is one pixel
    return font


def text_mask(text: str, size_px: int) -> np.ndarray:
    """Coverage (0-1, float) of ``text`` rasterised at ``size_px`` pixels, ``(h, w)``."""
    font = _font(int(size_px))
    font.set_text(text, 0.0)
    font.draw_glyphs_to_bitmap(antialiased=True)
    return np.asarray(font.get_image(), dtype=float) / 255.0


def _blend(region: np.ndarray, color: np.ndarray, alpha: np.ndarray) -> None:
    a = alpha[..., None]
    region[:] = (region * (1.0 - a) + color[None, None, :] * a).astype(np.uint8)


def draw_text(frame: np.ndarray, text: str, xy: Tuple[int, int], size_px: int, color=WHITE) -> int:
    """Draw ``text`` into ``frame`` (in place) with its top-left corner at ``xy``.

    Returns:
        The height of the drawn line, pixels (0 if nothing fitted).
    """
    mask = text_mask(text, size_px)
    x, y = int(xy[0]), int(xy[1])
    h = min(mask.shape[0], frame.shape[0] - y)
    w = min(mask.shape[1], frame.shape[1] - x)
    if h <= 0 or w <= 0:
        return 0
    _blend(frame[y : y + h, x : x + w], np.asarray(color, dtype=np.uint8), mask[:h, :w])
    return mask.shape[0]


def shade(frame: np.ndarray, box: Tuple[int, int, int, int], alpha: float = 0.55) -> None:
    """Darken ``frame[y0:y1, x0:x1]`` (in place) so text on it stays readable."""
    x0, y0, x1, y1 = box
    region = frame[max(y0, 0) : y1, max(x0, 0) : x1]
    region[:] = (region * (1.0 - alpha)).astype(np.uint8)


def overlay(
    frame: np.ndarray,
    lines: Sequence[str],
    speed_mps: float,
    target_mps: float,
) -> np.ndarray:
    """A copy of ``frame`` with text lines at the top left and a speed gauge at the bottom.

    The gauge spans 0 to twice the target (at least 0.2 m/s); its bar is the measured
    speed (green within ±20 % of the target, amber otherwise) and a white tick marks the
    target.
    """
    out = np.array(frame, dtype=np.uint8, copy=True)
    height, width = out.shape[:2]
    size = max(8, int(round(height / 22)))
    pad = max(2, size // 3)
    widest = max((text_mask(line, size).shape[1] for line in lines), default=0)
    line_h = size + pad
    shade(out, (0, 0, min(width, widest + 2 * pad), pad + line_h * len(lines)))
    y = pad
    for line in lines:
        draw_text(out, line, (pad, y), size)
        y += line_h
    # Speed gauge along the bottom edge.
    gauge_h = max(3, height // 40)
    y0 = height - gauge_h - pad
    x0, x1 = pad, width - pad
    full = max(2.0 * abs(target_mps), 0.2)
    shade(out, (x0 - 1, y0 - 1, x1 + 1, y0 + gauge_h + 1), alpha=0.6)
    fill = int(round(np.clip(speed_mps / full, 0.0, 1.0) * (x1 - x0)))
    near = abs(speed_mps - target_mps) <= ON_TARGET_FRACTION * max(abs(target_mps), 1e-9)
    out[y0 : y0 + gauge_h, x0 : x0 + fill] = GREEN if near else AMBER
    tick = x0 + int(round(np.clip(target_mps / full, 0.0, 1.0) * (x1 - x0)))
    out[max(y0 - 2, 0) : y0 + gauge_h + 2, max(tick - 1, 0) : tick + 1] = WHITE
    return out


# ---------------------------------------------------------------------------------------
# Writers
# ---------------------------------------------------------------------------------------
def _even(frame: np.ndarray) -> np.ndarray:
    """Pad to even width and height (H.264 in yuv420p needs both even)."""
    h, w = frame.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return frame
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


class VideoWriter:
    """An MP4 (H.264, yuv420p: plays in browsers) written frame by frame, plus a small GIF.

    Frames go to a temporary file next to ``path``; :meth:`close` moves it into place, so
    an interrupted run leaves no half-written video. The GIF keeps every ``gif_every``-th
    frame, shrunk to at most ``gif_width`` pixels wide, up to ``gif_max_frames`` frames.

    Args:
        path: the MP4 to write.
        fps: playback rate, frames/s (the rate the frames were rendered at: real time).
        gif_path: optional GIF to write as well.
        gif_fps: GIF frame rate, frames/s.
        gif_width: GIF width, pixels.
        gif_max_frames: cap on GIF frames (keeps the file small).
    """

    def __init__(
        self,
        path: PathLike,
        fps: float,
        gif_path: Optional[PathLike] = None,
        gif_fps: float = 8.0,
        gif_width: int = 200,
        gif_max_frames: int = 80,
    ) -> None:
        import imageio.v2 as imageio

        self.path = Path(path)
        self.fps = float(fps)
        self.gif_path = Path(gif_path) if gif_path is not None else None
        self.gif_every = max(1, int(round(self.fps / gif_fps)))
        self.gif_fps = self.fps / self.gif_every
        self.gif_width = int(gif_width)
        self.gif_max_frames = int(gif_max_frames)
        self.frames = 0
        self.size: Optional[Tuple[int, int]] = None  # (width, height)
        self._gif: List[np.ndarray] = []
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{self.path.stem}.", suffix=".mp4", dir=self.path.parent
        )
        os.close(fd)
        self._tmp = Path(tmp)
        self._writer = imageio.get_writer(
            str(self._tmp),
            format="FFMPEG",
            mode="I",
            fps=self.fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=["-movflags", "+faststart"],
        )

    def append(self, frame: np.ndarray) -> None:
        """Add one RGB frame ``(h, w, 3)`` uint8; every frame must have the same size."""
        frame = _even(np.asarray(frame, dtype=np.uint8))
        size = (frame.shape[1], frame.shape[0])
        if self.size is None:
            self.size = size
        elif size != self.size:
            raise ValueError(f"frame size {size} differs from the video's {self.size}")
        self._writer.append_data(frame)
        if self.gif_path is not None and self.frames % self.gif_every == 0:
            if len(self._gif) < self.gif_max_frames:
                self._gif.append(_shrink(frame, self.gif_width))
        self.frames += 1

    def close(self) -> None:
        """Finish the MP4 (and write the GIF); move them into place.

        Raises:
            ArtifactError: no frame was added (nothing would play).
        """
        self._writer.close()
        if self.frames == 0:
            self._tmp.unlink(missing_ok=True)
            raise ArtifactError("no video frames were rendered", "evaluate at least one cycle")
        os.chmod(self._tmp, 0o644)
        os.replace(self._tmp, self.path)
        if self.gif_path is not None and self._gif:
            write_gif(self.gif_path, self._gif, self.gif_fps)

    def abort(self) -> None:
        """Stop and delete the temporary file (after an error)."""
        try:
            self._writer.close()
        finally:
            self._tmp.unlink(missing_ok=True)


def _shrink(frame: np.ndarray, width: int) -> np.ndarray:
    """Downscale by an integer factor (box filter) to at most ``width`` pixels wide."""
    factor = max(1, int(np.ceil(frame.shape[1] / max(width, 1))))
    if factor == 1:
        return frame.copy()
    h = frame.shape[0] // factor * factor
    w = frame.shape[1] // factor * factor
    blocks = frame[:h, :w].reshape(h // factor, factor, w // factor, factor, 3)
    return blocks.mean(axis=(1, 3)).astype(np.uint8)


def write_gif(path: PathLike, frames: Sequence[np.ndarray], fps: float) -> Path:
    """Write an endlessly looping GIF through a temporary file and a rename."""
    from PIL import Image

    p = Path(path)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    with atomic_path(p) as tmp:
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=int(round(1000.0 / fps)),
            loop=0,
            optimize=False,
        )
    return p


def read_video(path: PathLike) -> Tuple[int, Tuple[int, int], float]:
    """Decode a video and return ``(frame count, (width, height), fps)`` (for checks)."""
    import imageio.v2 as imageio

    reader = imageio.get_reader(str(path), format="FFMPEG")
    try:
        fps = float(reader.get_meta_data().get("fps", 0.0))
        count = 0
        size = (0, 0)
        for frame in reader:
            count += 1
            size = (frame.shape[1], frame.shape[0])
    finally:
        reader.close()
    return count, size, fps
