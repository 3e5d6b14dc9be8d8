"""Evaluation with pictures: metrics, an MP4 and GIF of the robot, plots, and ``report.html``.

:func:`evaluate` runs a :class:`Subject` (a gait file, or a trained policy that chooses the
parameters every cycle) through :func:`~dogzilla_gait.envs.evaluate.evaluate_params` at
one or several target speeds, optionally also in randomised worlds, and traces the first
episode of each (speed, world) with :class:`~dogzilla_gait.envs.trace.TraceRecorder`.
:func:`write_outputs` turns the result into the files the user asked for, each written
atomically: nothing half-written stays behind when something fails.
"""

from __future__ import annotations

import datetime as _dt
import html
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from dogzilla_gait.atomic import atomic_path
from dogzilla_gait.envs import plots
from dogzilla_gait.envs.evaluate import Chooser, evaluate_params
from dogzilla_gait.envs.gait_env import check_target_speed
from dogzilla_gait.envs.model import SimOptions
from dogzilla_gait.envs.trace import EpisodeTrace, TraceRecorder
from dogzilla_gait.envs.video import VideoWriter, overlay
from dogzilla_gait.errors import ArtifactError, ConfigError
from dogzilla_gait.policies.gait import PARAM_RANGES, GaitParams

PathLike = Union[str, Path]

# The worlds ``--randomize`` draws, one per episode: foot friction, every body's mass,
# each servo's kp and kv (SimOptions' ranges), and the 40-100 ms command latency quoted
# for XGO-class robots (SimOptions' own default is the 20-80 ms bench range).
RANDOMIZE_OPTIONS = SimOptions(randomize=True, latency_range_s=(0.040, 0.100))
RANDOMIZE_RANGES: Dict[str, Tuple[float, float]] = {
    "foot_friction": RANDOMIZE_OPTIONS.foot_friction_range,
    "mass_scale": RANDOMIZE_OPTIONS.mass_scale_range,
    "kp_scale": RANDOMIZE_OPTIONS.kp_scale_range,
    "kv_scale": RANDOMIZE_OPTIONS.kv_scale_range,
    "latency_s": RANDOMIZE_OPTIONS.latency_range_s,
}
VIDEO_NAME = "episode.mp4"
GIF_NAME = "episode.gif"
JSON_NAME = "evaluation.json"
HTML_NAME = "report.html"
DEFAULT_FPS = 30.0
WARMUP_CYCLES = 1  # as evaluate_params: the step from standing is left out


# ---------------------------------------------------------------------------------------
# What is evaluated, and how
# ---------------------------------------------------------------------------------------
@dataclass
class Subject:
    """Something to evaluate.

    Attributes:
        name: shown in titles (the gait file or run directory).
        kind: ``"gait"`` (fixed parameters) or ``"policy"`` (chosen every cycle).
        make_env: ``(**overrides) -> DogzillaGaitEnv``; the overrides are env keywords.
        params_for_speed: the parameters a cycle starts from at a target speed (a policy
            replaces them every cycle).
        make_chooser: for a policy, ``env -> chooser`` (see ``evaluate_params``).
        steady_params: for a policy, the one parameter set that stands for the sets it
            chose in an episode (cycle order): what its exported gait file would hold.
        model_hash: hash of the model the subject was tuned on (None if unknown).
        source: what to record about the origin (file path, run directory).
    """

    name: str
    kind: str
    make_env: Callable[..., Any]
    params_for_speed: Callable[[float], GaitParams]
    make_chooser: Optional[Callable[[Any], Chooser]] = None
    steady_params: Optional[Callable[[List[GaitParams]], GaitParams]] = None
    model_hash: Optional[str] = None
    source: Dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Settings:
    """How to evaluate.

    Attributes:
        speeds: target speeds, m/s.
        episodes: episodes per target speed (and world).
        seed: first episode seed.
        cycles: cycles per episode.
        randomize: also evaluate in randomised worlds (:data:`RANDOMIZE_OPTIONS`).
        render: render the traced episodes (for a video).
        width: frame width, pixels.
        height: frame height, pixels.
        fps: rendering rate, frames/s of simulated time (the video plays in real time).
        quality: render quality, ``"full"`` or ``"fast"`` (the env's ``render_quality``).
    """

    speeds: Tuple[float, ...]
    episodes: int = 1
    seed: int = 0
    cycles: int = 10
    randomize: bool = False
    render: bool = False
    width: int = 480
    height: int = 360
    fps: float = DEFAULT_FPS
    quality: str = "full"

    def __post_init__(self) -> None:
        object.__setattr__(self, "speeds", tuple(dict.fromkeys(float(v) for v in self.speeds)))
        if self.episodes < 1:
            raise ConfigError("--episodes must be at least 1", "use e.g. --episodes 3")
        if self.cycles <= WARMUP_CYCLES:
            raise ConfigError(
                f"--cycles {self.cycles}: at least {WARMUP_CYCLES + 1} are needed, since"
                f" {WARMUP_CYCLES} (the step from standing into the gait) is not scored",
                "use e.g. --cycles 10",
            )
        if not self.speeds:
            raise ConfigError("no target speed to evaluate", "give e.g. --target-speed 0.1")
        for v in self.speeds:
            check_target_speed(v, "--target-speed")
        if not (16 <= self.width <= 3840 and 16 <= self.height <= 2160):
            raise ConfigError(
                f"video size {self.width}x{self.height} is out of range",
                "use e.g. --video-size 480x360 (16x16 to 3840x2160)",
            )
        if not 1.0 <= self.fps <= 120.0:
            raise ConfigError(f"--fps {self.fps} is out of range", "use 1-120 frames/s")

    @property
    def conditions(self) -> Tuple[str, ...]:
        """The worlds evaluated, the reported one last."""
        return ("nominal", "randomised") if self.randomize else ("nominal",)

    def episodes_for(self, condition: str) -> int:
        """Episodes in a world: the nominal world is deterministic, so one suffices there
        when it is only the reference for a randomised evaluation."""
        return 1 if (self.randomize and condition == "nominal") else self.episodes

    @property
    def total_cycles(self) -> int:
        """Upper bound of the cycles to run (for the progress bar)."""
        per_speed = sum(self.episodes_for(c) for c in self.conditions) * self.cycles
        return per_speed * len(self.speeds)


@dataclass
class Evaluation:
    """The result of :func:`evaluate`.

    Attributes:
        report: the metrics, keyed like the fixed-gait evaluator's (first speed on top,
            ``per_speed`` with several speeds).
        rows: one metrics dict per (speed, world), for tables.
        traces: the traced episodes, ``(speed, world)`` order.
        video: the temporary MP4 (None without rendering).
        gif: the temporary GIF (None without rendering).
        video_size: ``(width, height)`` of the video, pixels.
    """

    report: Dict[str, Any]
    rows: List[Dict[str, Any]]
    traces: List[EpisodeTrace]
    video: Optional[Path] = None
    gif: Optional[Path] = None
    video_size: Optional[Tuple[int, int]] = None


def _ratio(new: Optional[float], ref: Optional[float]) -> Optional[float]:
    """new / ref when the reference is a positive number, else None."""
    if new is None or ref is None or not ref > 1e-9:
        return None
    return float(new) / float(ref)


def robustness(nominal: Dict[str, Any], randomised: Dict[str, Any]) -> Dict[str, Any]:
    """How much speed and margin a gait keeps in randomised worlds.

    Returns:
        ``speed_kept`` and ``margin_kept`` (randomised mean over nominal; None when the
        nominal value is not positive), the absolute changes ``speed_change_mps`` and
        ``margin_change_m``, and ``falls`` / ``episodes`` of the randomised worlds.
    """
    v_n, v_r = nominal["mean_speed_mps"], randomised["mean_speed_mps"]
    s_n, s_r = nominal["stability_margin_mean_m"], randomised["stability_margin_mean_m"]
    return {
        "speed_kept": _ratio(v_r, v_n),
        "margin_kept": _ratio(s_r, s_n),
        "speed_change_mps": float(v_r - v_n),
        "margin_change_m": None if s_n is None or s_r is None else float(s_r - s_n),
        "falls": randomised["falls"],
        "episodes": randomised["episodes"],
    }


class _Progress:
    """A tqdm bar on stderr (only when stderr is a terminal), or nothing without tqdm."""

    def __init__(self, total: int, desc: str, enabled: bool = True, unit: str = "cycle") -> None:
        self._bar = None
        if not enabled:
            return
        try:
            from tqdm.auto import tqdm
        except ImportError:
            return
        self._bar = tqdm(total=total, desc=desc, unit=unit, leave=False, disable=None)

    def update(self, n: int = 1) -> None:
        if self._bar is not None:
            self._bar.update(n)

    def set_description(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_description(text)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _signed(value: float, digits: int) -> str:
    """Fixed-width number without a "-0.000" (a tiny negative rounds to zero)."""
    text = f"{value:6.{digits}f}"
    return text.replace("-", " ") if float(text) == 0.0 else text


class _FrameSink:
    """Draws the overlay into each cycle's frames and streams them into the MP4."""

    def __init__(self, directory: Path, settings: Settings) -> None:
        self.directory = directory
        self.settings = settings
        self.writer: Optional[VideoWriter] = None

    def __call__(self, trace: EpisodeTrace, frames: List[np.ndarray], first: int) -> None:
        stride = max(1, int(round(1.0 / (self.settings.fps * trace.dt_s))))
        if self.writer is None:
            self.writer = VideoWriter(
                self.directory / VIDEO_NAME,
                fps=1.0 / (stride * trace.dt_s),
                gif_path=self.directory / GIF_NAME,
            )
        speed = trace.speed_over_last_cycle()
        margin = trace.margin_over_last_cycle()
        last = len(trace.t_s) - 1
        for k, frame in enumerate(frames):
            i = min(first + k * stride, last)
            lines = [
                f"{trace.condition}  cycle {trace.cycle[i]}/{self.settings.cycles}"
                f"  t {trace.t_s[i]:5.2f} s",
                f"target {trace.target_speed_mps:6.3f} m/s",
                f"speed  {_signed(speed[i], 3)} m/s",
                f"margin {_signed(margin[i] * 1000, 1)} mm",
            ]
            self.writer.append(overlay(frame, lines, float(speed[i]), trace.target_speed_mps))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()

    def abort(self) -> None:
        if self.writer is not None:
            self.writer.abort()


def evaluate(
    subject: Subject,
    settings: Settings,
    work_dir: Optional[Path] = None,
    progress: bool = True,
) -> Evaluation:
    """Run the evaluation; render the traced episodes into ``work_dir`` if asked.

    Args:
        subject: the gait file or policy.
        settings: speeds, episodes, worlds, rendering.
        work_dir: where the temporary MP4 and GIF go (required with ``settings.render``).
        progress: show a progress bar on stderr (when it is a terminal).
    """
    if settings.render and work_dir is None:
        raise ValueError("rendering needs a work_dir")
    sink = _FrameSink(work_dir, settings) if settings.render else None
    bar = _Progress(settings.total_cycles, "evaluate", enabled=progress)
    rows: List[Dict[str, Any]] = []
    traces: List[EpisodeTrace] = []
    per_speed: List[Dict[str, Any]] = []
    envs: Dict[str, Any] = {}
    choosers: Dict[str, Optional[Chooser]] = {}
    try:
        for speed in settings.speeds:
            mine: List[Dict[str, Any]] = []
            for condition in settings.conditions:
                if condition not in envs:
                    envs[condition] = _make_env(subject, settings, condition)
                    make = subject.make_chooser
                    choosers[condition] = make(envs[condition]) if make else None
                bar.set_description(f"evaluate {speed:.3f} m/s {condition}")
                recorder = TraceRecorder(envs[condition], condition, sink, fps=settings.fps)
                metrics = evaluate_params(
                    recorder,
                    subject.params_for_speed(speed),
                    speed,
                    episodes=settings.episodes_for(condition),
                    seed=settings.seed,
                    cycles=settings.cycles,
                    warmup_cycles=WARMUP_CYCLES,
                    chooser=choosers[condition],
                    progress=bar.update,
                )
                metrics["condition"] = condition
                if subject.kind == "policy":
                    # evaluate_params reports the parameters it started from; a policy's
                    # are the steady state of what it chose (first episode).
                    trace = recorder.trace
                    steady = subject.steady_params
                    chosen = [c.params for c in trace.cycles] if trace else []
                    metrics["params"] = steady(chosen).to_dict() if steady and chosen else None
                    metrics["params_source"] = "steady state of the policy's choices"
                mine.append(metrics)
                if recorder.trace is not None:
                    if subject.kind == "policy":
                        recorder.trace.chosen_fields = tuple(envs[condition].action_fields)
                    traces.append(recorder.trace)
            rows.extend(mine)
            # The reported row of a speed is its last world (randomised when asked).
            main = dict(mine[-1])
            if settings.randomize:
                main["nominal"] = dict(mine[0])
                main["robustness"] = robustness(mine[0], mine[-1])
            per_speed.append(main)
        if sink is not None:
            sink.close()
    except BaseException:
        if sink is not None:
            sink.abort()
        raise
    finally:
        bar.close()
        for env in envs.values():
            env.close()
    report: Dict[str, Any] = dict(per_speed[0])
    if len(per_speed) > 1:
        report["per_speed"] = per_speed
    report["model_hash"] = subject.model_hash
    report["evaluated_model_hash"] = current_model_hash()
    report.update(subject.source)
    report["settings"] = {
        "speeds_mps": list(settings.speeds),
        "episodes": settings.episodes,
        "seed": settings.seed,
        "cycles": settings.cycles,
        "warmup_cycles": WARMUP_CYCLES,
        "randomize": settings.randomize,
    }
    if settings.render:
        report["settings"]["render"] = {
            "width": settings.width,
            "height": settings.height,
            "fps": settings.fps,
            "quality": settings.quality,
        }
    if settings.randomize:
        report["randomization_ranges"] = {k: list(v) for k, v in RANDOMIZE_RANGES.items()}
    video = gif = None
    size = None
    if sink is not None and sink.writer is not None:
        video = work_dir / VIDEO_NAME
        gif = work_dir / GIF_NAME if (work_dir / GIF_NAME).exists() else None
        size = sink.writer.size
    return Evaluation(
        report=report, rows=rows, traces=traces, video=video, gif=gif, video_size=size
    )


def current_model_hash() -> str:
    """Hash of the robot model this evaluation ran on (gait files carry the one they were
    tuned on, which may differ)."""
    from dogzilla_gait.policies.gait_file import model_hash

    return model_hash()


def _make_env(subject: Subject, settings: Settings, condition: str) -> Any:
    # Explicit both ways: a run trained with randomisation is still judged in the nominal
    # world and in the same randomised worlds as everything else.
    overrides: Dict[str, Any] = {"max_cycles": settings.cycles, "randomize": False}
    if condition == "randomised":
        overrides.update(randomize=True, randomize_options=RANDOMIZE_OPTIONS)
    if settings.render:
        overrides.update(
            render_mode="rgb_array",
            render_width=settings.width,
            render_height=settings.height,
            render_quality=settings.quality,
        )
    env = subject.make_env(**overrides)
    return getattr(env, "unwrapped", env)


# ---------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------
TABLE_COLUMNS: Tuple[Tuple[str, str, str, float], ...] = (
    ("target m/s", "target_speed_mps", "{:.3f}", 1.0),
    ("world", "condition", "{}", 1.0),
    ("speed m/s", "mean_speed_mps", "{:.3f}", 1.0),
    ("kinem. m/s", "kinematic_speed_mps", "{:.3f}", 1.0),
    ("rms err m/s", "speed_error_rms_mps", "{:.3f}", 1.0),
    ("margin mm", "stability_margin_mean_m", "{:.1f}", 1000.0),
    ("min mm", "stability_margin_min_m", "{:.1f}", 1000.0),
    ("tilt deg", "max_tilt_deg", "{:.1f}", 1.0),
    ("slip mm", "contact_slip_mm", "{:.1f}", 1.0),
    ("CoT", "cost_of_transport", "{:.2f}", 1.0),
    ("falls", "falls", "{}", 1.0),
    ("episodes", "episodes", "{}", 1.0),
)


def cell(row: Dict[str, Any], key: str, fmt: str, scale: float) -> str:
    """One formatted table cell (``-`` for a missing value)."""
    value = row.get(key)
    if value is None:
        return "-"
    if isinstance(value, float):
        value = value * scale
    return fmt.format(value)


def format_table(rows: Sequence[Dict[str, Any]]) -> str:
    """The metrics as a fixed-width text table, one line per (speed, world)."""
    lines = ["  ".join(f"{name:>11}" for name, _, _, _ in TABLE_COLUMNS)]
    for r in rows:
        lines.append("  ".join(f"{cell(r, k, f, s):>11}" for _, k, f, s in TABLE_COLUMNS))
    return "\n".join(lines)


def robustness_lines(report: Dict[str, Any]) -> List[str]:
    """One sentence per speed: how much speed and margin the randomised worlds kept."""
    lines = []
    for r in report.get("per_speed", [report]):
        rob = r.get("robustness")
        if not rob:
            continue
        nominal = r["nominal"]
        speed = f"{r['mean_speed_mps']:.3f} vs {nominal['mean_speed_mps']:.3f} m/s nominal" + (
            "" if rob["speed_kept"] is None else f" ({rob['speed_kept'] * 100:.0f} % kept)"
        )
        margin_n = nominal["stability_margin_mean_m"]
        margin_r = r["stability_margin_mean_m"]
        if margin_n is None or margin_r is None:
            margin = "margin n/a"
        else:
            margin = f"margin {margin_r * 1000:.1f} vs {margin_n * 1000:.1f} mm nominal"
            if rob["margin_kept"] is not None:
                margin += f" ({rob['margin_kept'] * 100:.0f} % kept)"
            else:
                margin += " (no ratio: the nominal margin is not positive)"
        lines.append(
            f"randomised at {r['target_speed_mps']:.3f} m/s: speed {speed}, {margin}; "
            f"falls {rob['falls']}/{rob['episodes']}"
        )
    return lines


# ---------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------
def check_outputs(
    json_path: Optional[PathLike],
    video_path: Optional[PathLike],
    report_dir: Optional[PathLike],
    force: bool,
) -> None:
    """Refuse outputs that exist (without ``force``) or have the wrong form, before any work.

    Raises:
        ArtifactError: an output exists already or is a directory where a file is meant.
        ConfigError: the video path does not end in ``.mp4``.
    """
    for label, path in (("--json", json_path), ("--video", video_path)):
        if path is None:
            continue
        p = Path(path)
        if p.is_dir():
            raise ArtifactError(f"{label} {p} is a directory", "give a file path")
        if p.exists() and not force:
            raise ArtifactError(f"{p} exists already", "choose another path or pass --force")
    if video_path is not None and Path(video_path).suffix.lower() != ".mp4":
        raise ConfigError(f"--video {video_path} is not an .mp4 file", "name it e.g. run.mp4")
    if report_dir is not None:
        p = Path(report_dir)
        if p.exists() and not p.is_dir():
            raise ArtifactError(f"--report {p} is a file", "give a directory path")
        if p.exists() and not force:
            raise ArtifactError(
                f"report directory {p} exists already",
                "choose another --report DIR or pass --force to replace it",
            )


def _copy_atomic(src: Path, dst: Path) -> None:
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def replace_dir(staging: Path, target: Path) -> None:
    """Move a finished staging directory to ``target``, replacing an old one last."""
    if target.exists():
        trash = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
        os.replace(target, trash / target.name)
        os.replace(staging, target)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(staging, target)


def write_report_dir(
    evaluation: Evaluation, directory: Path, title: str, progress: bool = True
) -> Dict[str, List[str]]:
    """Write the plots, the JSON and ``report.html`` into ``directory`` (which exists).

    The MP4 and GIF are expected in ``directory`` already (rendered there).

    Returns:
        The figure file names per traced episode label.
    """
    from dogzilla_gait.policies.gait_file import write_json_atomic

    speeds = list(dict.fromkeys(t.target_speed_mps for t in evaluation.traces))
    bar = _Progress(4 * len(speeds), "plots", enabled=progress, unit="figure")
    figures: Dict[str, List[str]] = {}
    try:
        for i, speed in enumerate(speeds):
            group = [t for t in evaluation.traces if t.target_speed_mps == speed]
            main = group[-1]
            stem = f"speed{i + 1}"
            names = [
                f"{stem}_feet.png",
                f"{stem}_gait_diagram.png",
                f"{stem}_speed_margin.png",
                f"{stem}_parameters.png",
            ]
            plots.plot_foot_trajectories(main, directory / names[0])
            bar.update()
            plots.plot_gait_diagram(main, directory / names[1])
            bar.update()
            plots.plot_speed_margin(group, directory / names[2])
            bar.update()
            plots.plot_parameters(group, directory / names[3])
            bar.update()
            figures[f"{speed!r}"] = names
    finally:
        bar.close()
    write_json_atomic(directory / JSON_NAME, evaluation.report, overwrite=True)
    page = render_html(evaluation, figures, title)
    tmp = directory / f".{HTML_NAME}.tmp"
    tmp.write_text(page, encoding="utf-8")
    os.replace(tmp, directory / HTML_NAME)
    return figures


def write_outputs(
    evaluation: Evaluation,
    work_dir: Path,
    title: str,
    json_path: Optional[PathLike] = None,
    video_path: Optional[PathLike] = None,
    report_dir: Optional[PathLike] = None,
    force: bool = False,
    progress: bool = True,
) -> List[Path]:
    """Write what was asked; ``work_dir`` (holding the rendered video) is consumed.

    With ``report_dir`` the work directory becomes the report (it must be a sibling
    created by :func:`make_work_dir`). Returns the paths written.
    """
    from dogzilla_gait.policies.gait_file import write_json_atomic

    written: List[Path] = []
    if video_path is not None:
        if evaluation.video is None:
            raise ArtifactError("no video was rendered", "evaluate with rendering enabled")
        _copy_atomic(evaluation.video, Path(video_path))
        written.append(Path(video_path))
    if json_path is not None:
        write_json_atomic(json_path, evaluation.report, overwrite=force)
        written.append(Path(json_path))
    if report_dir is not None:
        write_report_dir(evaluation, work_dir, title, progress=progress)
        replace_dir(work_dir, Path(report_dir))
        written.append(Path(report_dir) / HTML_NAME)
    return written


def make_work_dir(report_dir: Optional[PathLike], video_path: Optional[PathLike]) -> Path:
    """A fresh hidden directory beside the report (or the video), so renames stay atomic."""
    anchor = Path(report_dir) if report_dir is not None else Path(video_path or ".")
    parent = anchor.parent if report_dir is not None or video_path else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    name = anchor.name or "report"
    work = Path(tempfile.mkdtemp(prefix=f".{name}.tmp.", dir=parent))
    work.chmod(0o755)  # it becomes the report folder: readable like any other
    return work


# ---------------------------------------------------------------------------------------
# report.html
# ---------------------------------------------------------------------------------------
_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1150px;
       color: #222; padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { margin-top: 1.6em; }
.meta { color: #555; font-size: 0.9em; }
table { border-collapse: collapse; font-size: 0.88em; margin: 0.6em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.55em; text-align: right; }
th { background: #f0f0f0; } td.l, th.l { text-align: left; }
tr.kept td { background: #fff7e6; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.88em; color: #444; margin-top: 0.3em; }
.media { display: flex; gap: 1.5em; flex-wrap: wrap; align-items: flex-start; }
.flag { color: #a15c00; } .missing { color: #b00020; font-weight: bold; }
code { background: #f4f4f4; padding: 0 0.2em; }
"""
# Marks a file the page could not load (moved report, missing file) in the page itself
# and in body[data-broken], so a headless browser check can see it.
_SCRIPT = """
function broken(el) {
  var name = el.getAttribute('src') || el.currentSrc || '?';
  document.body.dataset.broken = (document.body.dataset.broken || '') + name + ' ';
  var note = document.createElement('p');
  note.className = 'missing';
  note.textContent = 'could not load ' + name + ' (keep report.html inside its folder)';
  el.insertAdjacentElement('afterend', note);
}
"""


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _metrics_table(rows: Sequence[Dict[str, Any]]) -> str:
    head = "".join(
        f'<th class="{"l" if k == "condition" else ""}">{_e(n)}</th>'
        for n, k, _, _ in TABLE_COLUMNS
    )
    body = []
    for r in rows:
        cells = "".join(
            f'<td class="{"l" if k == "condition" else ""}">{_e(cell(r, k, f, s))}</td>'
            for _, k, f, s in TABLE_COLUMNS
        )
        body.append(f"<tr>{cells}</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _robustness_table(report: Dict[str, Any]) -> str:
    rows = []
    for r in report.get("per_speed", [report]):
        rob = r.get("robustness")
        if not rob:
            continue

        def pct(x: Optional[float]) -> str:
            return "-" if x is None else f"{x * 100:.0f} %"

        change = rob["margin_change_m"]
        rows.append(
            f"<tr class='kept'><td>{r['target_speed_mps']:.3f}</td>"
            f"<td>{pct(rob['speed_kept'])}</td><td>{rob['speed_change_mps']:+.3f}</td>"
            f"<td>{pct(rob['margin_kept'])}</td>"
            f"<td>{'-' if change is None else f'{change * 1000:+.1f}'}</td>"
            f"<td>{rob['falls']}/{rob['episodes']}</td></tr>"
        )
    if not rows:
        return ""
    ranges = ", ".join(_range_text(k, lo, hi) for k, (lo, hi) in RANDOMIZE_RANGES.items())
    return (
        "<h2>Robustness</h2><p>What the gait keeps in randomised worlds (one world per "
        f"episode, uniform draws: {ranges}; mass and gains as factors on the nominal "
        "values), against the nominal world.</p><table><tr><th>target m/s</th>"
        "<th>speed kept</th><th>Δ speed m/s</th><th>margin kept</th><th>Δ margin mm</th>"
        f"<th>falls</th></tr>{''.join(rows)}</table>"
    )


def _range_text(name: str, low: float, high: float) -> str:
    if name == "latency_s":
        return f"latency {low * 1000:g}-{high * 1000:g} ms"
    return f"{_e(name)} {low:g}-{high:g}"


def _params_table(rows: Sequence[Dict[str, Any]]) -> str:
    names = list(PARAM_RANGES) + ["gait", "shape"]
    head = "<th>target m/s</th><th class='l'>world</th>" + "".join(f"<th>{n}</th>" for n in names)
    body = []
    for r in rows:
        p = r.get("params") or {}
        cells = "".join(
            f"<td>{_e(f'{p[n]:.3g}' if isinstance(p.get(n), float) else p.get(n, '-'))}</td>"
            for n in names
        )
        body.append(
            f"<tr><td>{r['target_speed_mps']:.3f}</td><td class='l'>{_e(r['condition'])}</td>"
            f"{cells}</tr>"
        )
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _figure(src: str, caption: str) -> str:
    return (
        f'<figure><img src="{_e(src)}" alt="{_e(caption)}" onerror="broken(this)">'
        f"<figcaption>{caption}</figcaption></figure>"
    )


def _trace_notes(trace: EpisodeTrace) -> str:
    notes = [f"latency {trace.latency_s * 1000:.0f} ms", f"{len(trace.cycles)} cycles"]
    draws = trace.randomization
    if draws.get("foot_friction"):
        fr = draws["foot_friction"]
        notes.append(f"foot friction {min(fr):.2f}-{max(fr):.2f}")
    if draws.get("mass_scale"):
        ms = draws["mass_scale"][1:]
        notes.append(f"mass factors {min(ms):.2f}-{max(ms):.2f}")
    fell = [c.index for c in trace.cycles if c.fell]
    if fell:
        notes.append(f"episode ended in cycle {fell[0]}")
    return "; ".join(notes)


def render_html(evaluation: Evaluation, figures: Dict[str, List[str]], title: str) -> str:
    """The static report page: relative links only, no server, no external URL."""
    report = evaluation.report
    settings = report.get("settings", {})
    per_speed = report.get("per_speed", [report])
    flags = [
        f"<li class='flag'>{r['target_speed_mps']:.3f} m/s ({_e(r['condition'])}): {_e(f)}</li>"
        for r in evaluation.rows
        for f in r.get("flags", [])
    ]
    when = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{_e(title)}</title><style>{_CSS}</style><script>{_SCRIPT}</script></head>",
        "<body>",
        f"<h1>{_e(title)}</h1>",
        f"<p class='meta'>{_e(when)} · tuned on model {_e(report.get('model_hash') or 'unknown')}"
        f", evaluated on model {_e(report.get('evaluated_model_hash') or 'unknown')}"
        f" · {settings.get('episodes', '?')} episode(s) × {settings.get('cycles', '?')} cycles"
        f" per speed · seed {settings.get('seed', '?')} · the first cycle of each episode"
        " (the step from standing) is left out of speed and margin · "
        f"<a href='{JSON_NAME}'>{JSON_NAME}</a></p>",
        "<h2>Results</h2>",
        _metrics_table(evaluation.rows),
        "<p class='meta'>speed: mean forward speed per cycle; kinem.: stride / period, what "
        "the feet command; margin: static stability margin (distance of the centre of mass "
        "to the support polygon's edge, mean and minimum); slip: foot travel while in "
        "contact per cycle; CoT: cost of transport.</p>",
    ]
    if flags:
        parts.append(f"<ul>{''.join(flags)}</ul>")
    parts.append(_robustness_table(report))
    parts.append("<h2>Parameters</h2>")
    parts.append(_params_table(evaluation.rows))
    if evaluation.video is not None:
        parts.append(
            "<h2>Video</h2><div class='media'>"
            f"<figure><video src='{VIDEO_NAME}' controls muted loop playsinline preload='metadata'"
            " onerror='broken(this)' onloadedmetadata='this.dataset.ok=1'"
            f" width='{min(640, (evaluation.video_size or (640, 0))[0])}'></video>"
            f"<figcaption><a href='{VIDEO_NAME}'>{VIDEO_NAME}</a>: the first episode of each "
            "target speed and world in real time, camera following the robot. Top left: "
            "target speed, speed and margin averaged over the last cycle; bottom: speed gauge "
            "(0 to twice the target; white tick: target; green within ±20 %).</figcaption>"
            "</figure>"
        )
        if evaluation.gif is not None:
            parts.append(
                f"<figure><img src='{GIF_NAME}' alt='animated preview' onerror='broken(this)'>"
                f"<figcaption><a href='{GIF_NAME}'>{GIF_NAME}</a>: small preview "
                "(8 frames/s, the first 10 s).</figcaption></figure>"
            )
        parts.append("</div>")
    for r in per_speed:
        speed = r["target_speed_mps"]
        names = figures.get(f"{speed!r}")
        if not names:
            continue
        group = [t for t in evaluation.traces if t.target_speed_mps == speed]
        main = group[-1]
        parts.append(f"<h2>Target {speed:.3f} m/s</h2>")
        parts.append(
            "<p class='meta'>"
            + "<br>".join(f"{_e(t.label)}: {_e(_trace_notes(t))}" for t in group)
            + "</p>"
        )
        parts.append(
            _figure(
                names[0],
                f"Feet in the leg frame ({_e(main.label)}): planned step function (dashed, "
                "thesis eqs. 29-31, as sent to the servos) against the measured foot "
                "relative to the body (solid, from the foot sensors and the base pose). The "
                "measured curve trails the plan by the command latency and the servo lag.",
            )
        )
        parts.append(
            _figure(
                names[1],
                f"Gait diagram ({_e(main.label)}): measured foot contact (dark) inside the "
                "planned support phases (light). The percentage is the time the two agree.",
            )
        )
        parts.append(
            _figure(
                names[2],
                "Forward speed against the target V_ref and the stability margin against "
                "S_ref; dotted: the kinematic speed the parameters command.",
            )
        )
        parts.append(_figure(names[3], "The gait parameters of every cycle."))
    parts.append("</body></html>")
    return "\n".join(p for p in parts if p)
