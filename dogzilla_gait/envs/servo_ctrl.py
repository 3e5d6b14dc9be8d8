"""The servo command pipeline: pure functions on ``(n_steps, n_actuators)`` ctrl trajectories.

What the real robot does to a command before its servo follows it, applied by the env to a
precomputed trajectory (one row per physics step, actuator order of
:mod:`dogzilla_gait.envs.constants`): :func:`delay_ctrl` (serial link, STM32, servo bus),
:func:`rate_limit_ctrl` (the servo's speed limit), :func:`deadband_ctrl` (its deadband) and
:func:`servo_ctrl`, the three with one calibration's parameters. :func:`step_mean_ctrl`
turns commands logged at arbitrary times into such a trajectory, each physics step's row
the mean of the delayed commands over that step. Numpy only, vectorised.
"""

from __future__ import annotations

from typing import Tuple, Union

import numpy as np


def _check_ctrl(ctrl: np.ndarray, initial: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    ctrl = np.asarray(ctrl, dtype=float)
    if ctrl.ndim != 2:
        raise ValueError(f"ctrl must have shape (n_steps, n_actuators), got {ctrl.shape}")
    initial = np.broadcast_to(np.asarray(initial, dtype=float), ctrl.shape[1:])
    return ctrl, initial


def delay_ctrl(ctrl: np.ndarray, steps: Union[int, np.ndarray], initial: np.ndarray) -> np.ndarray:
    """Delay a ctrl trajectory by a whole number of physics steps.

    ``out[t] = ctrl[t − steps]``, and ``initial`` (the command in force before the
    trajectory starts, e.g. the home pose) while ``t < steps``.

    Args:
        ctrl: commands, shape ``(n_steps, n_actuators)``, one row per physics step.
        steps: latency in steps, one for all actuators or one per actuator ``(n_actuators,)``.
        initial: command before the trajectory, ``(n_actuators,)`` or a scalar.

    Returns:
        The delayed trajectory, a new array of the same shape.
    """
    ctrl, initial = _check_ctrl(ctrl, initial)
    n_steps, n_act = ctrl.shape
    lag = np.broadcast_to(np.asarray(steps), (n_act,))
    if not np.issubdtype(lag.dtype, np.integer) or np.any(lag < 0):
        raise ValueError(f"steps must be non-negative integers, got {steps!r}")
    source = np.arange(n_steps)[:, None] - lag[None, :]  # row each output reads
    delayed = ctrl[np.maximum(source, 0), np.arange(n_act)[None, :]]
    return np.where(source >= 0, delayed, initial[None, :])


def step_mean_ctrl(
    cmd_t: np.ndarray,
    cmd_q: np.ndarray,
    prior: np.ndarray,
    step_t: np.ndarray,
    dt: float,
    delay_s: np.ndarray,
) -> np.ndarray:
    """The mean over each physics step of commands sent at arbitrary times, delayed.

    The command in force at time ``τ`` is the latest sent at or before ``τ − delay_s``
    (``prior`` before the first). Row ``k`` is its mean over ``[step_t[k], step_t[k] +
    dt)``: a command that arrives inside a step acts for the part of the step after it,
    so the trajectory moves continuously with the delay and with the commands' times,
    instead of in whole steps (on a 2 ms grid a 1 ms change of a delay either moves every
    command by a step or by nothing, depending on where the grid falls).

    Args:
        cmd_t: ``(m,)`` send times, s, non-decreasing.
        cmd_q: ``(m, n)`` commands.
        prior: ``(n,)`` the command in force before ``cmd_t[0]``.
        step_t: ``(k,)`` start time of each physics step, s.
        dt: physics timestep, s.
        delay_s: ``(n,)`` latency per column, s.

    Returns:
        ``(k, n)`` ctrl, one row per step.
    """
    cmd_t = np.asarray(cmd_t, dtype=float)
    excess = np.asarray(cmd_q, dtype=float) - np.asarray(prior, dtype=float)[None, :]
    # Integral of (command - prior) from the first send time up to each later send time.
    at_knots = np.concatenate(
        [np.zeros((1, excess.shape[1])), np.cumsum(excess[:-1] * np.diff(cmd_t)[:, None], axis=0)]
    )
    delays, column_delay = np.unique(
        np.broadcast_to(np.asarray(delay_s, dtype=float), (excess.shape[1],)), return_inverse=True
    )
    step_t = np.asarray(step_t, dtype=float)

    def integral(x: np.ndarray, cols: np.ndarray) -> np.ndarray:
        i = np.searchsorted(cmd_t, x, "right") - 1
        j = np.maximum(i, 0)
        inside = at_knots[j][:, cols] + excess[j][:, cols] * (x - cmd_t[j])[:, None]
        return np.where(i[:, None] >= 0, inside, 0.0)

    out = np.empty((step_t.size, excess.shape[1]))
    # Columns of one delay share their lookups into cmd_t (one delay per candidate in a
    # batch of shared fits): each distinct delay is searched once, whole rows gathered.
    for d, delay in enumerate(delays):
        cols = np.flatnonzero(column_delay.reshape(-1) == d)
        start = step_t - delay
        out[:, cols] = (integral(start + dt, cols) - integral(start, cols)) / dt
    return np.asarray(prior, dtype=float)[None, :] + out


def rate_limit_ctrl(
    ctrl: np.ndarray,
    dt: float,
    max_speed: Union[float, np.ndarray],
    initial: np.ndarray,
) -> np.ndarray:
    """Limit how fast the commanded angles move (a slew-rate limiter).

    ``out[t] = out[t−1] + clip(ctrl[t] − out[t−1], −max_speed·dt, +max_speed·dt)`` with
    ``out[−1] = initial``. Rows where the command moves slowly enough pass unchanged.

    The limiter is a nonlinear recursion with no cumulative closed form, so it loops over
    time steps, once, with 12-wide numpy rows; and only over the stretches where the
    limit is active: from a step the input itself exceeds the limit until the output has
    caught up with the input. Smooth trajectories cost one vectorised pass.

    Args:
        ctrl: commands (rad), shape ``(n_steps, n_actuators)``, one row every ``dt``.
        dt: time between rows (s).
        max_speed: limit (rad/s), scalar or ``(n_actuators,)``; ``inf`` disables it.
        initial: command before the trajectory (rad), ``(n_actuators,)`` or a scalar.

    Returns:
        The limited trajectory, a new array of the same shape.
    """
    ctrl, initial = _check_ctrl(ctrl, initial)
    n_steps, n_act = ctrl.shape
    max_step = np.broadcast_to(np.asarray(max_speed, dtype=float) * dt, (n_act,))
    if np.any(max_step <= 0):
        raise ValueError(f"max_speed * dt must be > 0, got {max_speed!r} * {dt!r}")
    out = ctrl.copy()
    jumps = np.abs(np.diff(ctrl, axis=0, prepend=initial[None, :]))
    too_fast = np.flatnonzero(np.any(jumps > max_step, axis=1))
    t = 0
    for start in too_fast.tolist():
        if start < t:  # still inside the stretch handled below
            continue
        prev = out[start - 1] if start > 0 else initial
        t = start
        while t < n_steps:
            gap = ctrl[t] - prev
            # Where the target is within reach take it exactly, so catching up is exact.
            prev = np.where(np.abs(gap) <= max_step, ctrl[t], prev + np.sign(gap) * max_step)
            out[t] = prev
            t += 1
            if np.array_equal(prev, ctrl[t - 1]):
                break
    return out


def deadband_ctrl(
    ctrl: np.ndarray, deadband: Union[float, np.ndarray], initial: np.ndarray
) -> np.ndarray:
    """A servo deadband on a ctrl trajectory (the play operator).

    ``out[t] = clip(out[t−1], ctrl[t] − deadband, ctrl[t] + deadband)`` with ``out[−1] =
    initial``: the target the servo follows moves only once the command has moved more
    than ``deadband`` away from it, and then trails it by ``deadband``. Zero passes the
    commands unchanged.

    Like :func:`rate_limit_ctrl`, a recursion: it loops over time steps with 12-wide (or
    batch-wide) numpy rows, only over the rows where some column moves.

    Args:
        ctrl: commands (rad), ``(n_steps, n_actuators)``.
        deadband: half-width (rad), scalar or ``(n_actuators,)``, >= 0.
        initial: target before the trajectory (rad), ``(n_actuators,)`` or a scalar.

    Returns:
        The trajectory the servos follow, a new array of the same shape.
    """
    ctrl, initial = _check_ctrl(ctrl, initial)
    n_steps, n_act = ctrl.shape
    band = np.broadcast_to(np.asarray(deadband, dtype=float), (n_act,))
    if np.any(band < 0):
        raise ValueError(f"deadband must be >= 0, got {deadband!r}")
    if not np.any(band > 0):
        return ctrl.copy()
    out = np.empty_like(ctrl)
    moves = np.flatnonzero(np.any(np.diff(ctrl, axis=0, prepend=initial[None, :]) != 0, axis=1))
    prev = initial.copy()
    last = 0
    for t in moves.tolist():
        out[last:t] = prev  # a command that does not change leaves the target where it is
        prev = np.clip(prev, ctrl[t] - band, ctrl[t] + band)
        out[t] = prev
        last = t + 1
    out[last:] = prev
    return out


def servo_ctrl(
    ctrl: np.ndarray,
    dt: float,
    delay_s: np.ndarray,
    max_speed_radps: np.ndarray,
    deadband_rad: np.ndarray,
    initial: np.ndarray,
) -> np.ndarray:
    """What the servos follow when sent ``ctrl``: delay, then slew limit, then deadband.

    The serial link and the servo bus delay the command; the servo's controller slews
    its target no faster than its speed limit and ignores moves within its deadband.

    Args:
        ctrl: commands (rad), ``(n_steps, n_actuators)`` every ``dt``.
        dt: physics timestep, s.
        delay_s, max_speed_radps, deadband_rad: per actuator ``(n_actuators,)`` (or
            scalars); the delay is rounded to whole steps.
        initial: the command in force before ``ctrl`` (rad).
    """
    ctrl, initial = _check_ctrl(ctrl, initial)
    n_act = ctrl.shape[1]
    steps = np.rint(np.broadcast_to(np.asarray(delay_s, dtype=float), (n_act,)) / dt)
    out = delay_ctrl(ctrl, steps.astype(int), initial)
    out = rate_limit_ctrl(out, dt, max_speed_radps, initial)
    return deadband_ctrl(out, deadband_rad, initial)
