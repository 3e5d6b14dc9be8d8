"""What makes a servo fit fast keeps it the same: the stand's replay model, the per-step
command means of columns that share a delay, searches side by side."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest

from dogzilla_gait.deploy.calibration.servo_session import plan_servos
from dogzilla_gait.deploy.wire.firmware import STAND_SERVO_DEG
from dogzilla_gait.envs import constants as consts
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.envs.servo_ctrl import step_mean_ctrl
from dogzilla_gait.identify import servo_logs, servo_replay, servo_sim, servos
from dogzilla_gait.policies.calibration_data import Servos

PLAN = plan_servos("stand", STAND_SERVO_DEG, **servo_sim.SHORT_PLAN)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stand")
    truth = servo_sim.BENCH_TRUTHS[0][1]
    servo_sim.simulate_session(truth, PLAN, folder / "servos.jsonl", jitter_s=0.0005, seed=1)
    return servo_logs.load_servo_logs([folder])


def _brute_mean(cmd_t, cmd_q, prior, step_t, dt, delay_s, per_step=2000):
    """Each step's mean of the delayed staircase, sampled densely."""
    tau = step_t[:, None] + (np.arange(per_step) + 0.5) * dt / per_step  # (k, per_step)
    out = np.empty((len(step_t), len(prior)))
    for j, d in enumerate(delay_s):
        i = np.searchsorted(cmd_t, tau - d, "right") - 1
        out[:, j] = np.where(i >= 0, cmd_q[np.maximum(i, 0), j], prior[j]).mean(axis=1)
    return out


def test_columns_that_share_a_delay_get_the_mean_of_their_own_delayed_commands():
    # A batch of three candidates of four columns each, two of them with the same delay:
    # the searches are shared, the means are still each column's own.
    rng = np.random.default_rng(5)
    cmd_t = np.sort(rng.uniform(0.0, 0.2, 40))
    cmd_q = rng.normal(size=(40, 12))
    prior = rng.normal(size=12)
    step_t = np.arange(-0.004, 0.25, 0.002)
    delay_s = np.repeat([0.0213, 0.0047, 0.0213], 4)
    got = step_mean_ctrl(cmd_t, cmd_q, prior, step_t, 0.002, delay_s)
    want = _brute_mean(cmd_t, cmd_q, prior, step_t, 0.002, delay_s)
    # 2000 samples a step resolve a jump's arrival to 1/2000 of it (jumps of a few rad).
    np.testing.assert_allclose(got, want, atol=5e-3)


def test_the_stand_replay_holds_the_base_fixed_and_follows_the_welded_robot(session):
    model = servo_replay.replay_model("stand", servos.DEFAULT_KINEMATICS)
    assert model.nq == consts.NUM_ACTUATORS and model.neq == 0  # no free joint, no weld
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    base = model.body(consts.ROOT_BODY).id
    assert data.xpos[base][2] == pytest.approx(model_lib.LIFT_HEIGHT_M)
    # The same commands in the env's stand model (free joint held by a weld): the weld's
    # give moves the joints by well under a read-back byte (8.5 mrad).
    replay = servo_replay.Replay("stand", servos.DEFAULT_KINEMATICS, 2)
    params = [servo_replay.servo_overrides(Servos())] * 2
    replay.set_candidates(params)
    fixed = np.concatenate(servo_replay.replay_windows(replay, params, session.windows, False), 1)
    welded = servo_replay.Replay("stand", servos.DEFAULT_KINEMATICS, 2,
                                 model=model_lib.load_model(lifted=True))  # fmt: skip
    welded.set_candidates(params)
    held = np.concatenate(servo_replay.replay_windows(welded, params, session.windows, False), 1)
    gap = np.abs(fixed - held)[0]
    assert gap.max() < 3e-3 and np.sqrt(np.mean(gap**2)) < 5e-4


def test_polishes_side_by_side_end_where_they_end_one_after_another(session, monkeypatch):
    monkeypatch.setattr(servos, "POLISH_SCREEN", 2)
    monkeypatch.setattr(servos, "POLISH_EVALUATIONS", 3)
    fitted, _ = servos.split(session.windows)
    windows = session.windows[: max(fitted) + 1]
    weights = np.zeros(len(windows))
    weights[fitted] = 1.0
    dim = len(servos.FITTED)
    truth = servos.to_unit(servo_sim.BENCH_TRUTHS[0][1], "shared")
    starts = [truth, np.clip(truth + 0.05, 0, 1), np.clip(truth - 0.05, 0, 1)]

    def run(n_replays):
        replays = [servo_replay.Replay("stand", servos.DEFAULT_KINEMATICS, dim + 1)
                   for _ in range(n_replays)]  # fmt: skip
        return servos.polish_screened(replays, windows, weights, "shared", starts)

    (alone, kept_alone), (side_by_side, kept) = run(1), run(2)
    assert len(side_by_side) == 3 and kept == kept_alone
    for (u1, c1, n1), (u2, c2, n2) in zip(alone, side_by_side):
        assert np.array_equal(u1, u2) and c1 == c2 and n1 == n2


def test_side_by_side_starts_a_job_once_those_it_comes_after_have_ended():
    # Two replays, four jobs: job 2 waits for job 0 (slow) and reads its result; job 1
    # and job 3 need nothing, so the second replay runs them meanwhile.
    log = []

    def job(i, seconds):
        def run(replay, done):
            log.append(("start", i, replay))
            time.sleep(seconds)
            log.append(("end", i, replay))
            return (i, done[0] if i == 2 else None)

        return run

    jobs = [job(0, 0.3), job(1, 0.05), job(2, 0.01), job(3, 0.05)]
    out = servos.side_by_side(["a", "b"], jobs, after=[(), (), (0,), ()])
    assert out == [(0, None), (1, None), (2, (0, None)), (3, None)]
    at = {(what, i): k for k, (what, i, _) in enumerate(log)}
    assert at[("start", 2)] > at[("end", 0)]
    assert at[("end", 1)] < at[("end", 0)] and at[("end", 3)] < at[("end", 0)]  # no wait
    slow = next(r for _, i, r in log if i == 0)
    assert {r for _, i, r in log if i in (1, 3)} == {"ab".replace(slow, "")}  # the other one

    def broken(replay, done):
        raise ValueError("a broken job")

    with pytest.raises(ValueError, match="a broken job"):
        servos.side_by_side(["a", "b"], [broken, job(1, 0.01)])
