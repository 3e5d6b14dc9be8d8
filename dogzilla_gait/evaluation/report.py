"""Evaluating a gait file or a trained policy: metrics per speed and world, traces, video.

:func:`evaluate` runs a :class:`Subject` (a gait file, or a trained policy that chooses the
parameters every cycle) through :func:`~dogzilla_gait.envs.evaluate.evaluate_params` at
one or several target speeds, optionally also in randomised worlds, and traces the first
episode of each (speed, world) with :class:`~dogzilla_gait.evaluation.trace.TraceRecorder`.
:mod:`~dogzilla_gait.evaluation.tables` prints the result, :mod:`~dogzilla_gait.evaluation.outputs`
writes the files the user asked for and :mod:`~dogzilla_gait.evaluation.html` the page.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

from dogzilla_gait.envs import metrics as metric_names
from dogzilla_gait.envs.evaluate import Chooser, evaluate_params
from dogzilla_gait.envs.gait_spaces import check_target_speed
from dogzilla_gait.envs.randomization import SimOptions
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.evaluation.progress import Progress
from dogzilla_gait.evaluation.trace import EpisodeTrace, TraceRecorder
from dogzilla_gait.evaluation.video import VideoWriter, overlay
from dogzilla_gait.policies.gait import GaitParams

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
PARETO_FIGURE = "pareto.png"  # with --pareto: the front the gait is compared with
PATH_FIGURE = "path.png"  # a steering evaluation: the walked path over the commanded one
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
    v_n, v_r = nominal[metric_names.MEAN_SPEED], randomised[metric_names.MEAN_SPEED]
    s_n, s_r = nominal[metric_names.MARGIN_MEAN], randomised[metric_names.MARGIN_MEAN]
    return {
        "speed_kept": _ratio(v_r, v_n),
        "margin_kept": _ratio(s_r, s_n),
        "speed_change_mps": float(v_r - v_n),
        "margin_change_m": None if s_n is None or s_r is None else float(s_r - s_n),
        "falls": randomised[metric_names.FALLS],
        "episodes": randomised[metric_names.EPISODES],
    }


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
    bar = Progress(settings.total_cycles, "evaluate", enabled=progress)
    rows: List[Dict[str, Any]] = []
    traces: List[EpisodeTrace] = []
    per_speed: List[Dict[str, Any]] = []
    worlds = _Worlds(subject, settings)
    try:
        for speed in settings.speeds:
            mine: List[Dict[str, Any]] = []
            for condition in settings.conditions:
                bar.set_description(f"evaluate {speed:.3f} m/s {condition}")
                metrics, trace = evaluate_world(
                    subject, settings, worlds, speed, condition, sink, bar.update
                )
                mine.append(metrics)
                if trace is not None:
                    traces.append(trace)
            rows.extend(mine)
            per_speed.append(speed_result(mine, settings.randomize))
        if sink is not None:
            sink.close()
    except BaseException:
        if sink is not None:
            sink.abort()
        raise
    finally:
        bar.close()
        worlds.close()
    report = build_report(per_speed, subject, settings)
    video = gif = None
    size = None
    if sink is not None and sink.writer is not None:
        video = work_dir / VIDEO_NAME
        gif = work_dir / GIF_NAME if (work_dir / GIF_NAME).exists() else None
        size = sink.writer.size
    return Evaluation(
        report=report, rows=rows, traces=traces, video=video, gif=gif, video_size=size
    )


class _Worlds:
    """One env (and, for a policy, its chooser) per world, made on first use."""

    def __init__(self, subject: Subject, settings: Settings) -> None:
        self.subject = subject
        self.settings = settings
        self.envs: Dict[str, Any] = {}
        self.choosers: Dict[str, Optional[Chooser]] = {}

    def get(self, condition: str) -> Tuple[Any, Optional[Chooser]]:
        if condition not in self.envs:
            env = _make_env(self.subject, self.settings, condition)
            self.envs[condition] = env
            make = self.subject.make_chooser
            self.choosers[condition] = make(env) if make else None
        return self.envs[condition], self.choosers[condition]

    def close(self) -> None:
        for env in self.envs.values():
            env.close()


def evaluate_world(
    subject: Subject,
    settings: Settings,
    worlds: _Worlds,
    speed: float,
    condition: str,
    sink: Optional[_FrameSink],
    progress: Callable[[int], None],
) -> Tuple[Dict[str, Any], Optional[EpisodeTrace]]:
    """The metrics of one (speed, world), and the trace of its first episode."""
    env, chooser = worlds.get(condition)
    recorder = TraceRecorder(env, condition, sink, fps=settings.fps)
    metrics = evaluate_params(
        recorder,
        subject.params_for_speed(speed),
        speed,
        episodes=settings.episodes_for(condition),
        seed=settings.seed,
        cycles=settings.cycles,
        warmup_cycles=WARMUP_CYCLES,
        chooser=chooser,
        progress=progress,
    )
    metrics["condition"] = condition
    trace = recorder.trace
    if subject.kind == "policy":
        # evaluate_params reports the parameters it started from; a policy's are the
        # steady state of what it chose (first episode).
        steady = subject.steady_params
        chosen = [c.params for c in trace.cycles] if trace else []
        metrics["params"] = steady(chosen).to_dict() if steady and chosen else None
        metrics["params_source"] = "steady state of the policy's choices"
        if trace is not None:
            trace.chosen_fields = tuple(env.action_fields)
    return metrics, trace


def speed_result(worlds: List[Dict[str, Any]], randomize: bool) -> Dict[str, Any]:
    """The reported row of a speed: its last world (randomised when asked), with the
    nominal world and the robustness beside it."""
    main = dict(worlds[-1])
    if randomize:
        main["nominal"] = dict(worlds[0])
        main["robustness"] = robustness(worlds[0], worlds[-1])
    return main


def build_report(
    per_speed: List[Dict[str, Any]], subject: Subject, settings: Settings
) -> Dict[str, Any]:
    """The evaluation's JSON document: first speed on top, the settings and the origin."""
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
    return report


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
