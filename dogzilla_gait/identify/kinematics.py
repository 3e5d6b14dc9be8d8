"""Fit leg geometry and servo zero to (foot command, servo read-back) pairs.

The firmware maps a foot command ``p`` (leg frame, mm, as the wire carries it) to servo
angles by its inverse kinematics (thesis §4.2, closed form) and its servo zero:
``s = sign * (deg(q(p; L1, L2, L3)) - offset)`` per joint kind (thesis eq. 11 inverted).
The robot reports ``s`` rounded down to a byte of the vendor MOTOR_LIMIT scale
(:mod:`dogzilla_gait.deploy.wire.protocol`); the decoder returns the centre of that byte's bin,
so the read-back error is uniform within ±half a step (shoulder 0.12°, thigh 0.31°, calf
0.25°), a standard deviation of step/√12.

:func:`fit_kinematics` solves, for each of the 8 sign combinations, the least-squares
problem (``scipy.optimize.least_squares``) in L1, L2, L3 and the three offsets with the
residual ``(predicted - read back) / step`` (so every joint weighs by its resolution), and
keeps the combination with the lowest cost. The spread of each parameter is the standard
deviation from the Jacobian at the optimum, ``sqrt(diag((JᵀJ)⁻¹) · σ²)``. Read-backs at the
ends of a servo's range (within :data:`LIMIT_MARGIN_DEG` of MOTOR_LIMIT) are left out:
the firmware may have clipped them, so they do not carry the IK's angle.
"""

from __future__ import annotations

import datetime
import itertools
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, List, Sequence, Tuple, Union

import numpy as np
from scipy.optimize import least_squares

from dogzilla_gait.deploy.log_schemas import KINEMATICS_LOG
from dogzilla_gait.deploy.wire import bytemaps, registers
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.identify.logs import log_records
from dogzilla_gait.policies.calibration import stance_problem
from dogzilla_gait.policies.calibration_data import DEFAULT_KINEMATICS, Kinematics, ServoZero
from dogzilla_gait.policies.kinematics import (
    JOINT_NAMES,
    LEG_NAMES,
    MOTOR_LIMIT_DEG,
    joint_angles_all,
    joint_to_servo,
    leg_frame_to_body,
)

PathLike = Union[str, Path]
PARAM_NAMES = (
    "l1_mm",
    "l2_mm",
    "l3_mm",
    "shoulder_offset_deg",
    "thigh_offset_deg",
    "calf_offset_deg",
)
SERVO_STEP_DEG = np.array([scale.step for scale in bytemaps.MOTOR_SCALES])  # joint order
QUANTISATION_SD_STEPS = 1.0 / np.sqrt(12.0)  # uniform error within one byte step
MIN_MOVE_BYTES = 4  # a joint whose read-back spans fewer bytes than this did not move
MIN_POSES = 8  # more than the 6 continuous parameters, with room for the residual
DEFAULT_MAX_RMS_STEPS = 1.0  # worse than this: the servos did not follow the firmware IK
MAX_TILT_RANGE_DEG = 5.0  # a lifted body stays level; one standing on its legs tilts
SIGN_COST_RATIO = 4.0  # the best sign combination must beat the next by this factor
LENGTH_BOUNDS_MM = (5.0, 300.0)
# A read-back this close to a MOTOR_LIMIT end may be a servo the firmware clipped (its
# target beyond the end) that stopped just short of it: it does not carry the IK's angle.
LIMIT_MARGIN_DEG = 1.5


def _truth(
    l1: float, l2: float, l3: float, offsets: Sequence[float], signs: Sequence[int]
) -> Kinematics:
    s, t, c = (ServoZero(float(o), int(g)) for o, g in zip(offsets, signs))
    return Kinematics(l1, l2, l3, s, t, c)


# Hidden robots of ``dogzilla-gait bench kinematics``: the vendor CAD's lengths, zeros a few
# degrees off, and servos mounted the other way.
BENCH_TRUTHS: Tuple[Tuple[str, Kinematics], ...] = (
    ("assumed", DEFAULT_KINEMATICS),
    ("calf80", _truth(31.6, 60.0, 80.0, (0.0, 6.0, 90.0), (1, -1, -1))),
    ("mixed", _truth(33.0, 58.0, 80.0, (-2.0, 6.0, 95.0), (1, -1, -1))),
    ("cad", _truth(49.3, 60.0, 84.6, (0.0, 0.0, 90.0), (1, -1, -1))),
    ("flipped", _truth(31.6, 60.0, 75.0, (1.5, -30.0, 90.0), (-1, 1, 1))),
)


@dataclass(frozen=True)
class KinematicPairs:
    """The pairs of one or more calibration logs.

    Attributes:
        feet_mm: ``(N, 4, 3)`` foot commands as the wire carried them (leg frame, mm).
        servo_bytes: ``(N, 4, 3)`` read-back bytes (joint order; 0-255).
        settled: ``(N,)`` whether the read-back had settled.
        imu_deg: ``(N, 3)`` roll, pitch, yaw at each pose (NaN where not logged).
        sources: the log files.
        firmware: firmware versions seen.
    """

    feet_mm: np.ndarray
    servo_bytes: np.ndarray
    settled: np.ndarray
    imu_deg: np.ndarray
    sources: Tuple[str, ...] = ()
    firmware: Tuple[str, ...] = ()

    @property
    def servo_deg(self) -> np.ndarray:
        """The read-backs in degrees (centre of each byte's bin)."""
        out = np.empty(self.servo_bytes.shape)
        for j, scale in enumerate(bytemaps.MOTOR_SCALES):
            out[..., j] = scale.to_values(self.servo_bytes[..., j])
        return out


def servo_bytes_from_deg(servo_deg: np.ndarray) -> np.ndarray:
    """The bytes the firmware reports for servo angles (deg, ``(..., 3)`` joint order)."""
    out = np.empty(np.shape(servo_deg), dtype=np.int64)
    for j, scale in enumerate(bytemaps.MOTOR_SCALES):
        out[..., j] = scale.to_bytes(np.asarray(servo_deg, dtype=float)[..., j])
    return out


def predict_servo_deg(kin: Kinematics, feet_mm: np.ndarray) -> np.ndarray:
    """Servo angles (deg, ``(N, 4, 3)``) a firmware of this calibration sets for foot
    commands (leg frame, mm, ``(N, 4, 3)``): its IK and servo zero, before clipping."""
    g = kin.geometry
    body = leg_frame_to_body(feet_mm, None, g)
    q, _ = joint_angles_all(body, geometry=g, return_mask=True)
    return np.asarray(joint_to_servo(q, kin))


def simulate_pairs(truth: Kinematics, feet_mm: np.ndarray) -> KinematicPairs:
    """What a lifted robot of calibration ``truth`` would log: the wire's foot bytes in,
    the firmware's IK, MOTOR_LIMIT clipping and the read-back bytes out (no link)."""
    feet = np.stack(
        [bytemaps.decode_leg_positions(bytemaps.encode_leg_positions(f)) for f in feet_mm]
    )
    servo = np.stack([bytemaps.encode_motor_angles(s) for s in predict_servo_deg(truth, feet)])
    angles = np.stack([bytemaps.decode_motor_angles(bytes(b)) for b in servo])
    level = np.zeros((len(feet), 3))
    return KinematicPairs(feet, servo_bytes_from_deg(angles), np.ones(len(feet), dtype=bool), level)


# ---------------------------------------------------------------------------------------
# Logs
# ---------------------------------------------------------------------------------------
def log_path(
    path: PathLike, log_name: str = KINEMATICS_LOG.file_name, how: str = "--kinematics"
) -> Path:
    """The log file of a folder calibrate wrote (or the file itself).

    Raises:
        ArtifactError: no such folder or file, or only an unfinished ``.part`` log.
    """
    p = Path(path)
    if p.is_dir():
        log = p / log_name
        if not log.exists():
            partial = p / (log_name + ".part")
            if partial.exists():
                raise ArtifactError(
                    f"{partial} is an unfinished session", "run dogzilla-gait calibrate again"
                )
            raise ArtifactError(f"{p} holds no {log_name}", f"give a folder calibrate {how} wrote")
        return log
    if not p.is_file():
        raise ArtifactError(f"{p} does not exist", f"give a folder calibrate {how} wrote")
    return p


def load_kinematic_logs(paths: Sequence[PathLike]) -> KinematicPairs:
    """Read the pairs of calibration logs (folders or ``kinematics.jsonl`` files).

    Raises:
        ArtifactError: a missing, unfinished, truncated or wrong-schema log, a bad record;
            the message names the file and line.
    """
    feet: List[Any] = []
    servo: List[Any] = []
    settled: List[bool] = []
    imu: List[Any] = []
    sources: List[str] = []
    firmware: List[str] = []
    for path in paths:
        log = log_path(path)
        sources.append(str(log))
        ended = False
        for number, where, record in log_records(log):
            kind = record.get("type")
            if number == 1:
                version = KINEMATICS_LOG.version
                if kind != "header" or record.get("schema_version") != version:
                    raise ArtifactError(
                        f"{where}: not a calibration log of schema version {version}",
                        "record it again with this version of dogzilla-gait calibrate",
                    )
                if record.get("kind") != KINEMATICS_LOG.kind:
                    raise ArtifactError(
                        f"{where}: a {record.get('kind')!r} log, not a kinematic one",
                        "give the folders of calibrate --kinematics",
                    )
                firmware.append(str(record.get("firmware", "")))
            elif kind == "pose":
                try:
                    f = np.asarray(record["wire_mm"], dtype=float).reshape(len(LEG_NAMES), 3)
                    raw = bytes.fromhex(record["readback_bytes"])
                except (KeyError, ValueError, TypeError):
                    raise ArtifactError(
                        f"{where}: a pose record without its pair", "record it again"
                    ) from None
                if len(raw) != registers.N_MOTORS:
                    raise ArtifactError(
                        f"{where}: {len(raw)} read-back bytes, not 12", "record it again"
                    )
                angles = bytemaps.decode_motor_angles(raw)
                feet.append(f)
                servo.append(servo_bytes_from_deg(angles))
                settled.append(bool(record.get("settled", False)))
                imu.append(record.get("imu_deg") or [np.nan] * 3)
            elif kind == "end":
                ended = True
        if not ended:
            raise ArtifactError(f"{log} is truncated (no end record)", "run calibrate again")
    if not feet:
        raise ArtifactError("the logs hold no poses", "run dogzilla-gait calibrate --kinematics")
    return KinematicPairs(
        np.array(feet),
        np.array(servo),
        np.array(settled),
        np.array(imu, dtype=float),
        tuple(sources),
        tuple(firmware),
    )


# ---------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------
# The report's name of a KinematicFit field, where it differs from the field's.
REPORT_NAMES = {"n_poses": "poses", "n_residuals": "residuals"}


@dataclass
class KinematicFit:
    """The result of :func:`fit_kinematics`.

    Attributes:
        kinematics: the fitted calibration section (its ``fit`` holds the report below).
        spread: one standard deviation per parameter (:data:`PARAM_NAMES`).
        rms_deg: residual RMS per joint kind, deg.
        rms_steps: residual RMS over all joints in byte steps (quantisation alone: 0.29).
        rms_per_leg_deg: residual RMS per leg (all joints), deg.
        byte_match: fraction of read-backs whose predicted byte equals the one read.
        sign_cost_ratio: cost of the second-best sign combination over the best.
        n_poses, n_residuals: poses used and residuals fitted.
        excluded: read-backs left out and why.
    """

    kinematics: Kinematics
    spread: Dict[str, float]
    rms_deg: Dict[str, float]
    rms_steps: float
    rms_per_leg_deg: Dict[str, float]
    byte_match: float
    sign_cost_ratio: float
    n_poses: int
    n_residuals: int
    excluded: Dict[str, int] = field(default_factory=dict)

    def report(self) -> Dict[str, Any]:
        """Plain values for the calibration file's ``kinematics.fit``."""
        return {
            REPORT_NAMES.get(f.name, f.name): getattr(self, f.name)
            for f in fields(self)
            if f.name != "kinematics"
        }


def _kinematics(theta: np.ndarray, signs: Sequence[int]) -> Kinematics:
    s, t, c = (ServoZero(float(theta[3 + j]), int(signs[j])) for j in range(3))
    return Kinematics(float(theta[0]), float(theta[1]), float(theta[2]), s, t, c)


def _usable(pairs: KinematicPairs) -> Tuple[np.ndarray, Dict[str, int]]:
    """Mask ``(N, 4, 3)`` of read-backs to fit, and the counts of those left out."""
    angles = pairs.servo_deg
    lo, hi = MOTOR_LIMIT_DEG[:, 0], MOTOR_LIMIT_DEG[:, 1]
    at_limit = (angles <= lo + LIMIT_MARGIN_DEG) | (angles >= hi - LIMIT_MARGIN_DEG)
    unsettled = np.broadcast_to(~pairs.settled[:, None, None], angles.shape)
    use = ~at_limit & ~unsettled
    return use, {
        "at_motor_limit": int(at_limit.sum()),
        "not_settled": int((unsettled & ~at_limit).sum()),
    }


def check_moved(pairs: KinematicPairs) -> None:
    """Refuse logs in which a joint's read-back never moved (servos off, a leg held).

    Raises:
        ArtifactError: naming the joints that did not move.
    """
    span = pairs.servo_bytes.max(axis=0) - pairs.servo_bytes.min(axis=0)  # (4, 3) bytes
    still = [f"{LEG_NAMES[i]} {JOINT_NAMES[j]}" for i, j in np.argwhere(span < MIN_MOVE_BYTES)]
    if len(still) == span.size:
        raise ArtifactError(
            f"no leg moved: every servo read-back stayed within {int(span.max())} byte(s) over "
            f"{len(pairs.feet_mm)} poses",
            "check that the servos are powered (loaded) and follow foot commands; calibrate again",
        )
    if still:
        raise ArtifactError(
            f"these joints did not move over {len(pairs.feet_mm)} poses: {', '.join(still)}",
            "check those servos and that nothing holds the legs, then calibrate again",
        )
    attitude = pairs.imu_deg[:, :2]
    logged = np.all(np.isfinite(attitude), axis=1)
    tilt = np.ptp(attitude[logged], axis=0) if logged.any() else np.zeros(2)
    if np.any(tilt > MAX_TILT_RANGE_DEG):
        raise ArtifactError(
            f"the body tilted while the legs moved (roll range {tilt[0]:.1f} deg, pitch range "
            f"{tilt[1]:.1f} deg): the robot stood on its legs instead of hanging from a stand",
            "lift the robot onto a stand with its legs free, and calibrate again",
        )
    distinct = len(np.unique(np.round(pairs.feet_mm.reshape(len(pairs.feet_mm), -1), 3), axis=0))
    if distinct < MIN_POSES:
        raise ArtifactError(
            f"only {distinct} distinct poses; the fit needs at least {MIN_POSES}",
            "calibrate with a larger --grid",
        )


def fit_kinematics(
    pairs: KinematicPairs,
    max_rms_steps: float = DEFAULT_MAX_RMS_STEPS,
) -> KinematicFit:
    """Identify L1, L2, L3 and the servo zero of each joint kind from the pairs.

    Raises:
        ArtifactError: the legs did not move, too few poses, no sign combination fits
            within ``max_rms_steps`` (the read-backs do not follow foot commands through any
            leg: a robot standing on its feet, a blocked or loaded leg), or the signs are
            ambiguous.
    """
    check_moved(pairs)
    use, excluded = _usable(pairs)
    if use.sum() < 3 * MIN_POSES:
        raise ArtifactError(
            f"only {int(use.sum())} read-backs usable ({excluded})",
            "keep the grid inside the servos' range and let poses settle (--settle-timeout)",
        )
    results = _fits_per_sign(pairs, use)
    best_cost, signs, res = results[0]
    r = res.fun
    rms_steps = float(np.sqrt(np.mean(r**2)))
    ratio = results[1][0] / best_cost if best_cost > 0 else float("inf")
    _check_fit(rms_steps, max_rms_steps, ratio)
    spread = _parameter_spread(res)
    kin = _kinematics(res.x, signs)
    rms_deg, per_leg, match = _fit_errors(kin, pairs, use)
    return KinematicFit(
        kinematics=kin,
        spread={name: float(s) for name, s in zip(PARAM_NAMES, spread)},
        rms_deg=rms_deg,
        rms_steps=rms_steps,
        rms_per_leg_deg=per_leg,
        byte_match=match,
        sign_cost_ratio=float(ratio),
        n_poses=int(len(pairs.feet_mm)),
        n_residuals=int(r.size),
        excluded=excluded,
    )


def _fits_per_sign(pairs: KinematicPairs, use: np.ndarray) -> List[Tuple[float, Any, Any]]:
    """A least-squares fit for each of the eight servo sign combinations, best first."""
    feet = pairs.feet_mm
    measured = pairs.servo_deg
    step = np.broadcast_to(SERVO_STEP_DEG, measured.shape)
    base = DEFAULT_KINEMATICS
    q_default = np.rad2deg(
        joint_angles_all(
            leg_frame_to_body(feet, None, base.geometry), geometry=base.geometry, return_mask=True
        )[0]
    )

    def residuals(theta: np.ndarray, signs: Sequence[int]) -> np.ndarray:
        predicted = predict_servo_deg(_kinematics(theta, signs), feet)
        return ((predicted - measured) / step)[use]

    results = []
    lo = [LENGTH_BOUNDS_MM[0]] * 3 + [-180.0] * 3
    hi = [LENGTH_BOUNDS_MM[1]] * 3 + [180.0] * 3
    for signs in itertools.product((1, -1), repeat=3):
        # Start each offset where the assumed geometry puts it for these signs.
        offsets = [
            float(
                np.clip(
                    np.median((q_default[..., j] - signs[j] * measured[..., j])[use[..., j]]),
                    -179,
                    179,
                )
            )
            for j in range(3)
        ]
        x0 = np.array([base.l1_mm, base.l2_mm, base.l3_mm] + offsets)
        res = least_squares(
            residuals, x0, args=(signs,), bounds=(lo, hi), x_scale=[10, 10, 10, 5, 5, 5]
        )
        results.append((float(res.cost), signs, res))
    results.sort(key=lambda item: item[0])
    return results


def _check_fit(rms_steps: float, max_rms_steps: float, ratio: float) -> None:
    """Refuse a best fit that misses the read-backs, or signs the fits cannot tell apart."""
    if rms_steps > max_rms_steps:
        raise ArtifactError(
            f"the read-backs do not follow the foot commands through any leg geometry: residual "
            f"{rms_steps:.2f} byte steps RMS (the byte rounding alone gives "
            f"{QUANTISATION_SD_STEPS:.2f}); the servos did not reach their commands, as on a "
            "robot standing on its feet or with a leg blocked",
            "lift the robot onto a stand with its legs free, and calibrate again",
        )
    if ratio < SIGN_COST_RATIO:
        raise ArtifactError(
            f"the servo signs cannot be told apart (next-best fit only {ratio:.1f}x worse)",
            "calibrate with a larger --grid so that every joint moves further",
        )


def _parameter_spread(res: Any) -> np.ndarray:
    """Each fitted parameter's standard error from the Jacobian (inf when it is singular)."""
    r = res.fun
    m, n = r.size, res.x.size
    sigma2 = float(r @ r) / max(m - n, 1)
    jac = res.jac
    try:
        cov = np.linalg.inv(jac.T @ jac) * sigma2
        return np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        return np.full(n, np.inf)


def _fit_errors(
    kin: Kinematics, pairs: KinematicPairs, use: np.ndarray
) -> Tuple[Dict[str, float], Dict[str, float], float]:
    """The fit's RMS error per joint kind and per leg, degrees, and its byte match."""
    feet = pairs.feet_mm
    resid_deg = predict_servo_deg(kin, feet) - pairs.servo_deg
    rms_deg = {
        name: float(np.sqrt(np.mean(resid_deg[..., j][use[..., j]] ** 2)))
        for j, name in enumerate(JOINT_NAMES)
    }
    per_leg = {
        name: float(np.sqrt(np.mean(resid_deg[:, i][use[:, i]] ** 2)))
        for i, name in enumerate(LEG_NAMES)
    }
    predicted_bytes = servo_bytes_from_deg(predict_servo_deg(kin, feet))
    match = float(np.mean((predicted_bytes == pairs.servo_bytes)[use]))
    return rms_deg, per_leg, match


def with_report(fit: KinematicFit, sources: Sequence[str], firmware: Sequence[str]) -> Kinematics:
    """The fitted section with its ``fit`` report (logs, firmware, date) attached.

    Raises:
        ArtifactError: the fitted legs cannot stand at the default stance.
    """
    problem = stance_problem(fit.kinematics)
    if problem is not None:
        raise ArtifactError(
            f"the fitted calibration cannot stand: {problem}",
            "check the robot (a bent leg, a servo off its spline) and calibrate again",
        )
    report = dict(
        fit.report(),
        logs=list(sources),
        firmware=sorted(set(firmware)),
        date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    )
    k = fit.kinematics
    return Kinematics(k.l1_mm, k.l2_mm, k.l3_mm, k.shoulder, k.thigh, k.calf, fit=report)


def fit_table(fit: KinematicFit) -> List[str]:
    """Lines for the user: each parameter fitted, its spread, the assumed value."""
    k, d = fit.kinematics, DEFAULT_KINEMATICS
    fitted = [k.l1_mm, k.l2_mm, k.l3_mm] + list(k.servo_offset_deg)
    assumed = [d.l1_mm, d.l2_mm, d.l3_mm] + list(d.servo_offset_deg)
    lines = [f"{'parameter':<22}{'fitted':>10}{'± 1 sd':>10}{'assumed':>10}"]
    for name, value, default in zip(PARAM_NAMES, fitted, assumed):
        lines.append(f"{name:<22}{value:>10.2f}{fit.spread[name]:>10.3f}{default:>10.2f}")
    signs = " ".join(f"{n} {int(s):+d}" for n, s in zip(JOINT_NAMES, k.servo_sign))
    lines.append(f"signs: {signs} (next-best combination {fit.sign_cost_ratio:.0f}x the cost)")
    rms = ", ".join(f"{n} {v:.3f}" for n, v in fit.rms_deg.items())
    legs = ", ".join(f"{n} {v:.3f}" for n, v in fit.rms_per_leg_deg.items())
    lines.append(
        f"residual RMS (deg): {rms}; per leg: {legs}; {fit.rms_steps:.2f} byte steps "
        f"(rounding alone {QUANTISATION_SD_STEPS:.2f}); {100 * fit.byte_match:.0f} % of bytes "
        f"predicted exactly; {fit.n_poses} poses, {fit.n_residuals} read-backs"
    )
    if any(fit.excluded.values()):
        lines.append(f"left out: {fit.excluded}")
    return lines
