"""``dogzilla-gait bench sim2real``: calibrate, fit, search and walk drawn bench robots.

For each robot drawn by ``random:SEED`` (:mod:`~dogzilla_gait.bench_robot.spec`) the
bench does what a robot owner does, through the wire only, each step a ``dogzilla-gait``
command against ``emulate --pty --sim --robot random:SEED``:

1. ``calibrate --kinematics`` (lifted) and ``fit``: the leg geometry and servo zero;
2. ``calibrate --stand`` (lifted) and ``fit``: the servo section, its held-out RMSE
   against the nominal servo's;
3. ``search --calibration``: a forward gait table on the fitted model, each trial in
   another randomised world around it;
4. ``deploy --log`` of each row on the robot standing on the floor, the walked distance
   from the emulator's own sim log (the tape measure), and ``compare`` of the first
   walk's log in the fitted model and in the nominal one: the speed each predicts for
   the commands sent, the joint error on that gait-like stream. Each row is walked
   ``Plan.walks`` times from a fresh emulator: the walked speed is their mean, and their
   spread says how closely any prediction can meet one walk (the tick times jitter
   from walk to walk, and a gait near its edge walks differently each time).

Only this module knows the drawn robot's truth (to score the kinematics fit); every
number the pipeline computes comes from the commands' outputs. The command itself is
:mod:`dogzilla_gait.commands.bench_sim2real`.
"""

from __future__ import annotations

import json
import math
import select
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterator, List, Sequence, Tuple

import numpy as np

from dogzilla_gait.errors import ArtifactError

# Seeds 0-999 are for developing the fitter; the bench judges on others by default.
JUDGE_SEED = 1000
SPEEDS_MPS = (0.10, 0.20, 0.25)
# The kinematic fit's residual bound on the bench robots, read-back byte steps (fit's own
# default, 1.0, is for servos that end on their commands).
KINEMATIC_MAX_RMS_STEPS = 3.0
# The walks stream at the thesis' 34 ms, where the logged tick has room for the servo
# read-back (at 20 ms only the IMU fits the 115200-baud line): the gait-like stream.
WALK_PERIOD_S = 0.034
# A walk that fell behind real time is not judged; it is walked again this many times in all.
WALK_ATTEMPTS = 2
# The drawn robot's physics in groups, for ``--ablate``: each group set back to the spec's
# defaults (BenchSpec()) while the rest stays drawn; "all" is the default robot itself.
PHYSICS_GROUPS: Dict[str, Tuple[str, ...]] = {
    "zeros": ("zero_offset_deg",),
    "geometry": ("body_length_m", "body_width_m", "l1_m", "l2_m", "l3_m"),
    "body": ("base_mass_kg", "leg_mass_scale", "inertia_scale", "com_offset_x_m",
             "com_offset_y_m", "com_offset_z_m"),
    "contact": ("foot_radius_m", "foot_friction", "contact_timeconst_s", "contact_dampratio",
                "contact_dmin", "contact_dmax", "contact_width_m"),
    "gears": ("backlash_rad", "coulomb_nm", "stribeck_nm", "stribeck_speed_radps",
              "viscous_nms"),
    "supply": ("supply_v", "sag_ohm"),
    "servo loop": ("kp_nm_per_rad", "kd_nms_per_rad", "deadband_rad", "pwm_deadband",
                   "rotor_inertia_kgm2", "stall_torque_nm", "no_load_speed_radps",
                   "stall_current_a", "command_delay_s"),
}  # fmt: skip


@dataclass(frozen=True)
class Plan:
    """How long each session runs: the full bench, or the pipeline's smoke run."""

    speeds_mps: Tuple[float, ...]
    kinematics_grid: Tuple[int, int, int]
    stand_args: Tuple[str, ...]
    fit_args: Tuple[str, ...]
    search_trials: int
    walk_s: float
    walks: int

    @classmethod
    def full(cls) -> Plan:
        return cls(SPEEDS_MPS, (4, 3, 4), (), (), 60, 8.0, 3)

    @classmethod
    def short(cls) -> Plan:
        return cls(
            (0.10,),
            (2, 2, 2),
            ("--frequencies", "1", "4", "--chirp", "2"),
            ("--generations", "2", "--restarts", "1", "--population", "4", "--bootstrap", "0",
             "--no-polish", "--max-rms-steps", "100"),
            4,
            3.0,
            1,
        )  # fmt: skip


# ---------------------------------------------------------------------------------------
# Running the commands
# ---------------------------------------------------------------------------------------
def cli(*args: str, timeout: float = 3600) -> str:
    """Run ``dogzilla-gait ARGS``; its stdout, or ArtifactError with its error line."""
    result = subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if result.returncode != 0:
        last = (result.stderr.strip().splitlines() or ["(no output)"])[-2:]
        raise ArtifactError(f"dogzilla-gait {args[0]} failed: {' '.join(last)}", "see above")
    return result.stdout


@contextmanager
def emulator(robot: str, *args: str) -> Iterator[str]:
    """``emulate --pty --sim --robot ROBOT ARGS`` for the block; yields its port.

    Stopped with Ctrl-C at the end, so it writes its ``--sim-log``.
    """
    proc = subprocess.Popen(
        [sys.executable, "-m", "dogzilla_gait", "emulate", "--pty", "--sim", "--robot", robot,
         *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], 60)
        first = proc.stdout.readline().split() if ready else []
        if len(first) < 2 or first[0] != "PTY":
            proc.kill()
            err = proc.stderr.read() if proc.stderr else ""
            raise ArtifactError(f"the emulator did not start: {err.strip()[-200:]}", "see above")
        yield first[1]
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()


# ---------------------------------------------------------------------------------------
# One robot
# ---------------------------------------------------------------------------------------
def kinematics_error(fitted: Dict[str, Any], truth: Any) -> Tuple[float, float]:
    """Largest error of the fitted segment lengths (mm) and servo zeros (deg).

    The calibration holds one zero per joint kind; the bench robot has one per servo, so
    the error in degrees is the worst servo's: its own zero against its kind's fitted one
    (both as moves from the nominal zero).
    """
    from dogzilla_gait.policies.calibration_data import DEFAULT_KINEMATICS
    from dogzilla_gait.policies.kinematics import JOINT_NAMES

    lengths = [truth.l1_m * 1e3, truth.l2_m * 1e3, truth.l3_m * 1e3]
    got = [fitted["l1_mm"], fitted["l2_mm"], fitted["l3_mm"]]
    mm = float(np.max(np.abs(np.subtract(got, lengths))))
    moved = [
        fitted[kind]["servo_offset_deg"] - getattr(DEFAULT_KINEMATICS, kind).servo_offset_deg
        for kind in JOINT_NAMES
    ]
    true_zero = np.asarray(truth.zero_offset_deg, dtype=float).reshape(4, 3)
    return mm, float(np.max(np.abs(true_zero - np.asarray(moved)[None, :])))


def calibrate(robot: str, plan: Plan, work: Path) -> Path:
    """The kinematic and stand sessions and their fits; the calibration file."""
    out = work / "calibration.json"
    grid = [str(n) for n in plan.kinematics_grid]
    with emulator(robot, "--lifted") as port:
        cli("calibrate", "--kinematics", "--yes", "--port", port, "--out", str(work / "kin"),
            "--grid", *grid)  # fmt: skip
    # A servo stops inside its deadband, and a lifted leg's weight holds it to one side of
    # its gear gap: the read-backs miss the commands by more than the byte rounding, so
    # the fit is let through and judged by its error against the truth instead.
    cli(
        "fit", str(work / "kin"), "--out", str(out), "--max-rms-steps", str(KINEMATIC_MAX_RMS_STEPS)
    )
    with emulator(robot, "--lifted") as port:
        cli("calibrate", "--stand", "--yes", "--port", port, "--out", str(work / "stand"),
            "--calibration", str(out), *plan.stand_args)  # fmt: skip
    cli("fit", str(work / "stand"), "--out", str(out), *plan.fit_args)
    return out


def search_table(calibration: Path, plan: Plan, work: Path) -> Path:
    """A forward gait table at the plan's speeds, searched on the fitted model with each
    trial in another randomised world around it (friction, masses, servo gains, latency):
    a gait tuned to the one fitted world sits where a small difference tips it over."""
    speeds = "[" + ", ".join(f"{v:g}" for v in plan.speeds_mps) + "]"
    out = work / "search"
    cli("search", "--config", "configs/search.yaml", "--calibration", str(calibration),
        "--set", f"eval.target_speeds_mps={speeds}", "--trials", str(plan.search_trials),
        "--set", "env.randomize=true", "--set", "search.vary_episode_seed=true",
        "--out", str(out), "--no-progress")  # fmt: skip
    return out / "best_gait.json"


def walk_logs(stem: Path) -> Tuple[Path, Path]:
    """A walk's two logs: the emulator's sim log (``STEM.sim.json``) and deploy's run log
    (``STEM.jsonl``)."""
    return stem.with_name(stem.name + ".sim.json"), stem.with_name(stem.name + ".jsonl")


def walk_once(
    robot: str, gait: Path, calibration: Path, speed: float, plan: Plan, stem: Path
) -> Dict[str, Any]:
    """Deploy one row on the floor once, logged to ``STEM.jsonl``; the emulator's sim log
    (``STEM.sim.json``, its tape measure) as a dict. A walk during which the machine fell
    behind real time (skipped simulated time) is walked once more before it fails."""
    sim_log, run_log = walk_logs(stem)
    for attempt in range(1, WALK_ATTEMPTS + 1):
        with emulator(robot, "--sim-log", str(sim_log)) as port:
            cli("deploy", str(gait), "--port", port, "--speed", f"{speed:g}", "--duration",
                f"{plan.walk_s:g}", "--calibration", str(calibration), "--log", str(run_log),
                "--period", str(WALK_PERIOD_S))  # fmt: skip
        summary = json.loads(sim_log.read_text())
        skipped = float(summary.get("skipped_commanded_s", 0.0))
        if skipped == 0:
            return summary
        print(f"  the walk at {speed:g} m/s skipped {skipped:.2f} s of simulated time "
              f"(attempt {attempt} of {WALK_ATTEMPTS})", flush=True)  # fmt: skip
        for log in (sim_log, run_log):  # kept beside the next attempt's, which is judged
            if log.exists():
                log.rename(
                    log.with_name(f"{stem.name}-behind-{attempt}{log.name[len(stem.name) :]}")
                )
    raise ArtifactError(
        f"the walk at {speed:g} m/s skipped {skipped:.2f} s of simulated time in each of "
        f"{WALK_ATTEMPTS} attempts (the machine was too busy): it is not judged",
        "run the bench again on a less loaded machine",
    )


def walk(
    robot: str, gait: Path, calibration: Path, speed: float, plan: Plan, work: Path
) -> Dict[str, Any]:
    """Deploy one row ``plan.walks`` times, measure the walks, compare the first in both
    models (the commands sent are the gait's own, the same in every walk)."""
    tag = f"{speed:.2f}"
    stems = [work / f"walk-{tag}"] + [work / f"walk-{tag}-{k}" for k in range(2, plan.walks + 1)]
    walks = [walk_once(robot, gait, calibration, speed, plan, stem) for stem in stems]
    distance = float(walks[0]["commanded_distance_x_m"])
    predicted = {}
    for name, extra in (("fitted", ("--calibration", str(calibration))), ("nominal", ())):
        cmp_dir = work / f"compare-{tag}-{name}"
        cli("compare", str(walk_logs(stems[0])[1]), "--distance-m",
            f"{max(distance, 0.0):.6f}", "--out", str(cmp_dir), *extra)  # fmt: skip
        predicted[name] = json.loads((cmp_dir / "compare.json").read_text())
    runs = [float(w["mean_speed_mps"]) for w in walks]
    return {
        "target_mps": speed,
        "walked_mps": float(np.mean(runs)),
        "walked_runs_mps": runs,
        "predicted_fitted_mps": predicted["fitted"]["speed"]["model_speed_mps"],
        "predicted_nominal_mps": predicted["nominal"]["speed"]["model_speed_mps"],
        "stream_error_fitted_mrad": _stream_mrad(predicted["fitted"]),
        "stream_error_nominal_mrad": _stream_mrad(predicted["nominal"]),
        "falls": int(sum(w.get("falls", 0) for w in walks)),
    }


def variant_spec(seed: int, group: str) -> Dict[str, Any]:
    """Robot ``random:SEED``'s spec (JSON object) with one physics group at the defaults."""
    from dogzilla_gait.bench_robot.spec import BenchSpec, draw_spec

    drawn, default = draw_spec(seed).to_json(), BenchSpec(seed=seed).to_json()
    keys = [k for k in default if k != "seed"] if group == "all" else PHYSICS_GROUPS[group]
    return dict(drawn, **{k: default[k] for k in keys})


def ablate(
    seed: int, gait: Path, calibration: Path, plan: Plan, work: Path
) -> Dict[str, List[Dict[str, Any]]]:
    """Walk every row once on the robot with each physics group set to the defaults: how
    much of the walk each unmodelled group sets. Group -> rows of target, walked, falls."""
    out: Dict[str, List[Dict[str, Any]]] = {}
    for group in (*PHYSICS_GROUPS, "all"):
        name = group.replace(" ", "-")
        spec = work / f"ablate-{name}.json"
        spec.write_text(json.dumps(variant_spec(seed, group)))
        out[group] = []
        for speed in plan.speeds_mps:
            stem = work / f"ablate-{name}-{speed:.2f}"
            walked = walk_once(str(spec), gait, calibration, speed, plan, stem)
            out[group].append(
                {"target_mps": speed, "walked_mps": float(walked["mean_speed_mps"]),
                 "falls": int(walked.get("falls", 0))}
            )  # fmt: skip
    return out


def _stream_mrad(compared: Dict[str, Any]) -> float:
    """RMS of the servo read-backs against the model's joints over the walk, mrad."""
    joints = compared["joints"].get("all")
    if joints is None:
        raise ArtifactError(
            "the walk's log has no servo read-backs to compare",
            f"stream at a period with room for them on the line (>= {WALK_PERIOD_S} s)",
        )
    return math.radians(joints["rmse_deg"]) * 1e3


def bench_robot(seed: int, plan: Plan, work: Path, ablation: bool = False) -> Dict[str, Any]:
    """Every number of one drawn robot: errors of the fits, predicted and walked speeds;
    with ``ablation``, the walks with each physics group at the defaults (:func:`ablate`)."""
    from dogzilla_gait.bench_robot.spec import draw_spec

    robot = f"random:{seed}"
    work.mkdir(parents=True)
    start = time.monotonic()
    calibration = calibrate(robot, plan, work)
    doc = json.loads(calibration.read_text())
    servo_fit = doc["servos"]["fit"]
    mm, deg = kinematics_error(doc["kinematics"], draw_spec(seed))
    gait = search_table(calibration, plan, work)
    speeds = [walk(robot, gait, calibration, v, plan, work) for v in plan.speeds_mps]
    ablated = ablate(seed, gait, calibration, plan, work) if ablation else None
    return {
        "seed": seed,
        "rmse_nominal_rad": servo_fit["rmse_before_rad"],
        "rmse_fitted_rad": servo_fit["rmse_after_rad"],
        "stream_error_mrad": float(np.mean([s["stream_error_fitted_mrad"] for s in speeds])),
        "stream_error_nominal_mrad": float(
            np.mean([s["stream_error_nominal_mrad"] for s in speeds])
        ),
        "kinematics_error_mm": mm,
        "kinematics_error_deg": deg,
        "speeds": speeds,
        **({"ablation": ablated} if ablated is not None else {}),
        "wall_s": time.monotonic() - start,
    }


# ---------------------------------------------------------------------------------------
# The bench
# ---------------------------------------------------------------------------------------
def byte_step_rad() -> float:
    """The read-back's resolution, RMS over the three joint kinds' byte steps, rad."""
    from dogzilla_gait.deploy.wire.bytemaps import MOTOR_SCALES

    return math.radians(math.sqrt(float(np.mean([scale.step**2 for scale in MOTOR_SCALES]))))


def passes(robot: Dict[str, Any]) -> bool:
    """The bench's goal for one robot: RMSE cut 3x (or to 1.5 byte steps), stream error at
    most 20 mrad, the walked speed (the walks' mean) within 10 % of the fitted prediction
    at every speed."""
    cut = robot["rmse_fitted_rad"] <= max(robot["rmse_nominal_rad"] / 3.0, 1.5 * byte_step_rad())
    stream = robot["stream_error_mrad"] <= 20.0
    speeds = all(
        abs(s["walked_mps"] - s["predicted_fitted_mps"]) <= 0.10 * abs(s["predicted_fitted_mps"])
        for s in robot["speeds"]
    )
    return bool(cut and stream and speeds)


def table_lines(robots: Sequence[Dict[str, Any]]) -> List[str]:
    """The markdown table the results page carries, one row per robot and speed."""
    lines = [
        "| robot | RMSE nominal / fitted (mrad) | stream error fitted / nominal (mrad) | "
        "kinematics (mm, deg) | target (m/s) | predicted nominal | predicted fitted | walked "
        "(mean) | each walk | falls |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in robots:
        rmse = f"{r['rmse_nominal_rad'] * 1e3:.1f} / {r['rmse_fitted_rad'] * 1e3:.1f}"
        for s in r["speeds"]:
            lines.append(
                f"| {r['seed']} | {rmse} "
                f"| {r['stream_error_mrad']:.1f} / {r['stream_error_nominal_mrad']:.1f} "
                f"| {r['kinematics_error_mm']:.2f}, {r['kinematics_error_deg']:.2f} "
                f"| {s['target_mps']:.2f} | {s['predicted_nominal_mps']:.3f} "
                f"| {s['predicted_fitted_mps']:.3f} | {s['walked_mps']:.3f} "
                f"| {', '.join(f'{v:.3f}' for v in s.get('walked_runs_mps', [s['walked_mps']]))} "
                f"| {s.get('falls', 0)} |"
            )
    return lines


def ablation_lines(robots: Sequence[Dict[str, Any]]) -> List[str]:
    """The ablation's markdown table: walked speed (m/s, F: it fell) per robot, physics
    group set to the defaults, and target; the drawn robot's mean walk first."""
    lines = []
    for r in robots:
        if "ablation" not in r:
            continue
        targets = [f"{s['target_mps']:.2f}" for s in r["speeds"]]
        if not lines:
            lines = [
                "| robot | set to the defaults | " + " | ".join(f"at {t}" for t in targets) + " |",
                "|---|---|" + "---|" * len(targets),
            ]
        drawn = [f"{s['walked_mps']:.3f}" for s in r["speeds"]]
        lines.append(f"| {r['seed']} | nothing (the walks' mean) | " + " | ".join(drawn) + " |")
        for group, rows in r["ablation"].items():
            cells = [f"{w['walked_mps']:.3f}{' F' if w['falls'] else ''}" for w in rows]
            lines.append(f"| {r['seed']} | {group} | " + " | ".join(cells) + " |")
    return lines
