"""Servo fits on simulated servo logs (no wire), and bad logs.

The simulated logs carry the read-back byte rounding and Gaussian timestamp jitter, but
they are made by the same replay the fit minimises: recovering their truth checks the
fit's self-consistency (its search reaches the minimum of its own model), not that it
identifies a robot built from other physics.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dogzilla_gait.deploy.calibration.servo_session import plan_servos
from dogzilla_gait.deploy.wire.firmware import STAND_SERVO_DEG
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.identify import servo_logs, servo_replay, servo_sim, servos
from dogzilla_gait.identify.servo_replay import replay_windows
from dogzilla_gait.policies.calibration_data import ServoParams, Servos

REPO = Path(__file__).resolve().parents[2]
PLAN = plan_servos("stand", STAND_SERVO_DEG, **servo_sim.SHORT_PLAN)


def cli(*args):
    return subprocess.run([sys.executable, "-m", "dogzilla_gait", *args], capture_output=True,
                          text=True, cwd=str(REPO), timeout=600)  # fmt: skip


@pytest.fixture(scope="module")
def good_log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("good")
    servo_sim.simulate_session(servo_sim.BENCH_TRUTHS[0][1], PLAN, folder / "servos.jsonl", seed=2)
    return folder


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, truth", servo_sim.BENCH_TRUTHS, ids=["weak-laggy", "stiff-quick", "heavy-rotor-sticky"]
)
def test_self_consistency_fit_recovers_servos_its_own_replay_made(tmp_path, name, truth):
    # No prior pulls the fit towards the nominal servo: the third truth's armature (x1.5)
    # and friction (x1.74) are not the nominal ones either.
    servo_sim.simulate_session(truth, PLAN, tmp_path / "servos.jsonl", jitter_s=0.0005, seed=1)
    fit = servos.fit_servos(servo_logs.load_servo_logs([tmp_path]), bootstrap=0)
    assert fit.rmse_before_rad >= 3.0 * fit.rmse_after_rad
    for kind in fit.servos.kinds():
        assert abs(kind.delay_s - truth.thigh.delay_s) <= 0.008
    # Below the torque limit kv and the joint damping act as one term: kv + damping is
    # what the read-backs identify (the fit holds damping at its nominal value).
    errors = servos.gain_errors(fit.servos.thigh, truth.thigh)
    assert max(abs(errors["kp"]), abs(errors["kv+damping"])) <= 0.15, errors


def test_the_bytes_are_those_the_firmware_would_report(good_log):
    logs = servo_logs.load_servo_logs([good_log])
    # Every read-back is the centre of a byte's bin: re-quantising changes nothing.
    for w in logs.windows:
        assert (
            abs(servo_logs.quantise_rad(w.read_q, servos.DEFAULT_KINEMATICS) - w.read_q).max()
            < 1e-12
        )
    assert len(logs.windows) == len(PLAN.segments)


def rewrite(src: Path, dst: Path, edit) -> Path:
    lines = (src / "servos.jsonl").read_text().splitlines()
    dst.mkdir()
    (dst / "servos.jsonl").write_text("".join(line + "\n" for line in edit(lines)))
    return dst


def _schema(lines):
    head = json.loads(lines[0])
    head["schema_version"] = 99
    return [json.dumps(head)] + lines[1:]


def _frozen(lines):
    first = next(json.loads(x)["bytes"] for x in lines if '"read"' in x)
    out = []
    for line in lines:
        record = json.loads(line)
        if record.get("type") == "read":
            record["bytes"] = first  # the servos never moved
        out.append(json.dumps(record))
    return out


@pytest.mark.parametrize(
    "edit, says",
    [
        (_schema, "schema version 1"),
        (lambda lines: lines[: len(lines) // 2], "truncated"),
        (lambda lines: lines[:-3] + [lines[-2][:20]], "not JSON"),
        (_frozen, "never moved"),
    ],
    ids=["wrong-schema", "truncated", "cut-mid-line", "frozen-read-backs"],
)
def test_bad_logs_are_refused_in_one_line_and_nothing_is_written(tmp_path, good_log, edit, says):
    bad = rewrite(good_log, tmp_path / "bad", edit)
    with pytest.raises(ArtifactError, match=says):
        servo_logs.load_servo_logs([bad])
    out = tmp_path / "calibration.json"
    out.write_text('{"schema_version": 1}\n')
    result = cli("fit", str(bad), "--out", str(out), "--report", str(tmp_path / "report"))
    assert result.returncode != 0 and says in result.stderr
    assert (
        result.stderr.startswith("dogzilla-gait: error:") and len(result.stderr.splitlines()) == 2
    )
    assert out.read_text() == '{"schema_version": 1}\n' and not (tmp_path / "report").exists()


def test_fit_refuses_to_merge_into_a_calibration_with_a_negative_gain(tmp_path, good_log):
    out = tmp_path / "calibration.json"
    text = json.dumps({"schema_version": 1, "servos": {"calf": {"kv": -0.1}}})
    out.write_text(text)
    result = cli("fit", str(good_log), "--out", str(out), "--generations", "1")
    assert result.returncode != 0 and "servos.calf.kv" in result.stderr
    assert out.read_text() == text


def test_unit_box_round_trips_the_parameters():
    p = ServoParams(kp=4.0, kv=0.05, frictionloss=0.01, armature=0.001, delay_s=0.07,
                    deadband_rad=0.01, max_speed_radps=12.0)  # fmt: skip
    back = servos.from_unit(servos.to_unit(Servos(p, p, p), "shared"), "shared")
    for key in servos.FITTED:
        assert getattr(back.calf, key) == pytest.approx(getattr(p, key), rel=1e-9)


@pytest.mark.parametrize("sharing", servos.SHARINGS)
def test_hops_move_the_delay_3_ms_and_kp_by_a_factor_1_58_either_way(sharing):
    # Inside the box after either hop (kp 0.3-3 times the nominal's, times the armature's).
    shoulder = ServoParams(kp=4.0, kv=0.05, delay_s=0.07, deadband_rad=0.01)
    thigh = ServoParams(kp=3.5, kv=0.04, armature=0.0006, delay_s=0.05, deadband_rad=0.005)
    kinds = Servos(shoulder, thigh, thigh)
    start = servos.to_unit(kinds, sharing)
    moved = [servos.from_unit(u, sharing) for u in servos.hops(start)]
    assert len(moved) == 4
    names = ("shoulder",) if sharing == "shared" else ("shoulder", "thigh", "calf")
    for name in names:
        was = getattr(kinds, name)
        got = [getattr(m, name) for m in moved]
        assert [g.delay_s - was.delay_s for g in got] == pytest.approx([-0.003, 0.003, 0, 0])
        assert [g.kp / was.kp for g in got] == pytest.approx([1, 1, 10**-0.2, 10**0.2])
        for g in got:  # nothing else moves
            for key in ("kv", "frictionloss", "armature", "deadband_rad", "max_speed_radps"):
                assert getattr(g, key) == pytest.approx(getattr(was, key), rel=1e-9)


@pytest.mark.parametrize("n_replays", [1, 2])
def test_the_restarts_run_at_population_10_then_16_and_every_end_is_kept(monkeypatch, n_replays):
    # Each pass: short runs from the valley starts, then its own best refined at a third of
    # the step; the lowest of all the runs is the best. CMA-ES is stood in for by a record
    # of its calls, each ending at a point and a cost the test chose for its run; the runs
    # go side by side on the replays, so their order of calls is not the test's business.
    calls = {}
    chosen = {"10 run 1": 5.0, "10 run 2": 4.0, "10 refining": 3.0,
              "16 run 1": 2.5, "16 run 2": 1.0, "16 refining": 2.0}  # fmt: skip
    ends = {name: 0.1 * (i + 1) for i, name in enumerate(chosen)}

    def cma(replay, windows, weights, sharing, mean, sigma, generations, population, seed,
            stage):  # fmt: skip
        assert stage.startswith("CMA-ES population")  # what the progress lines name
        name = stage.replace("CMA-ES population ", "").replace(", ", " ").split("/")[0]
        name = name.replace(" the best run", "")
        calls[name] = (population, sigma, generations, seed, np.array(mean), replay)
        return np.full(len(mean), ends[name]), chosen[name], population * generations

    monkeypatch.setattr(servos, "_cma", cma)
    start = np.full(len(servos.FITTED), 0.5)
    replays = [f"replay {i}" for i in range(n_replays)]
    graph = servos._Jobs()
    runs = servos._restart_jobs(graph, [], np.ones(1), "shared", start, 50, 10, 2, 7)
    best, cost, evaluations, got_ends = servos._restart_results(graph.run(replays), runs)
    assert sorted(calls) == sorted(chosen)
    for name, (population, sigma, generations, seed, _mean, replay) in calls.items():
        assert population == int(name[:2]) and replay in replays
        refining = name.endswith("refining")
        assert sigma == pytest.approx(0.1 if refining else 0.3)
        assert generations == (50 if refining else 25)
        assert seed == (9 if refining else 6 + int(name[-1]))
    armature = servos.FITTED.index("armature")
    for run, a in (("run 1", 0.5), ("run 2", 0.75)):  # the valley starts, each pass the same
        assert calls[f"10 {run}"][4][armature] == pytest.approx(a)
        assert calls[f"16 {run}"][4][armature] == pytest.approx(a)
    assert calls["10 refining"][4] == pytest.approx(ends["10 run 2"])  # its best short run
    assert calls["16 refining"][4] == pytest.approx(ends["16 run 2"])  # its own, not pass 10's
    # Every end, each pass's short runs then its refined run; the best is 16's run 2.
    order = ["10 run 1", "10 run 2", "10 refining", "16 run 1", "16 run 2", "16 refining"]
    assert [e[0] for e in got_ends] == pytest.approx([ends[n] for n in order])
    assert best == pytest.approx(ends["16 run 2"]) and cost == 1.0
    assert evaluations == 10 * (25 + 25 + 50) + 16 * (25 + 25 + 50)


@pytest.mark.parametrize("n_replays", [1, 2])
def test_every_start_gets_a_short_polish_and_the_lowest_two_polish_on(monkeypatch, n_replays):
    # polish is stood in for by a record of its calls: a short polish moves a start by 1
    # and ends at the cost the test chose for it; polishing on moves it by 10 more and
    # halves its cost. The two lowest short costs (starts 3 and 1) go on from where they
    # stopped, with the rest of the budget; every start's rollouts are counted.
    short_cost = {0.0: 5.0, 1.0: 2.0, 2.0: 4.0, 3.0: 1.0, 4.0: 3.0}
    calls = []

    def polish(replay, windows, weights, sharing, start, evaluations):
        calls.append((float(start[0]), evaluations, replay))
        if evaluations == servos.POLISH_SCREEN:
            return start + 1.0, short_cost[float(start[0])], 7
        return start + 10.0, short_cost[float(start[0]) - 1.0] / 2, 11

    monkeypatch.setattr(servos, "polish", polish)
    starts = [np.full(3, float(i)) for i in range(5)]
    replays = [f"replay {i}" for i in range(n_replays)]
    done, kept = servos.polish_screened(replays, [], np.ones(1), "shared", starts)
    assert servos.POLISH_KEEP == 2 and kept == [3, 1]
    rest = servos.POLISH_EVALUATIONS - servos.POLISH_SCREEN
    assert sorted(c[:2] for c in calls) == sorted(
        [(float(i), servos.POLISH_SCREEN) for i in range(5)] + [(4.0, rest), (2.0, rest)]
    )
    assert all(c[2] in replays for c in calls)
    assert [d[0][0] for d in done] == [1.0, 12.0, 3.0, 14.0, 5.0]
    assert [d[1] for d in done] == [5.0, 1.0, 4.0, 0.5, 3.0]
    assert [d[2] for d in done] == [7, 18, 7, 18, 7]


@pytest.mark.parametrize("n_replays", [1, 2])
def test_each_end_is_polished_once_its_own_run_ends_and_the_fit_is_the_lowest(
    monkeypatch, n_replays
):
    # CMA-ES and polish are stood in for. The eight runs end at points 0.1 ... 0.8 (each
    # pass's three short runs, then its refined run); a short polish of an end moves it
    # by 0.001 and costs what the test chose, polishing on moves it 0.002 more and halves
    # that; a hop lands higher. Each short polish waits for its own run only, the two
    # polishes on for every short one; the fit is the lowest polished on, whatever the
    # number of replays.
    dim = len(servos.FITTED)
    names = ["10 run 1", "10 run 2", "10 run 3", "10 refining",
             "16 run 1", "16 run 2", "16 run 3", "16 refining"]  # fmt: skip
    end_of = {name: 0.1 * (i + 1) for i, name in enumerate(names)}
    short_cost = {0.1: 5.0, 0.2: 2.0, 0.3: 6.0, 0.4: 4.0, 0.5: 1.5, 0.6: 7.0, 0.7: 3.0, 0.8: 8.0}

    def cma(replay, windows, weights, sharing, mean, sigma, generations, population, seed,
            stage):  # fmt: skip
        name = stage.replace("CMA-ES population ", "").replace(", ", " ").split("/")[0]
        name = name.replace(" the best run", "")
        return np.full(dim, end_of[name]), 10.0 - end_of[name], 1

    def polish(replay, windows, weights, sharing, start, evaluations):
        key = round(float(start[-1]), 3)
        if evaluations == servos.POLISH_SCREEN:
            return start + 0.001, short_cost.get(key, 100.0), 10
        return start + 0.002, short_cost.get(round(key - 0.001, 3), 200.0) / 2, 100

    monkeypatch.setattr(servos, "_cma", cma)
    monkeypatch.setattr(servos, "polish", polish)
    monkeypatch.setattr(servos, "window_errors", lambda *a: np.zeros((2, 1)))
    monkeypatch.setattr(servos, "rmse", lambda *a: np.zeros(2))
    graph = servos._Jobs()
    start = np.full(dim, 0.5)
    runs = servos._restart_jobs(graph, [], np.ones(1), "shared", start, 50, 10, 3, 0)
    ends = [(lambda done, j=j: done[j][0], (j,)) for j in servos._end_jobs(runs)]
    short, on = servos._screen_jobs(graph, [], np.ones(1), "shared", ends, "polish")
    assert [graph.after[i] for i in short] == [(j,) for j in servos._end_jobs(runs)]
    assert [graph.after[i] for i in on] == [tuple(short)] * servos.POLISH_KEEP
    replays = [f"replay {i}" for i in range(n_replays)]
    best, evaluations, report = servos._search(
        replays, [], np.ones(1), "shared", start, 50, 10, 3, 0, True
    )
    # The lowest short costs are 16 run 1 (1.5) and 10 run 2 (2.0): polished on, 0.75 and 1.
    assert report["polished_on"] == [4, 1]
    assert report["rmse_outside_bins_rad"] == [5.0, 1.0, 6.0, 4.0, 0.75, 7.0, 3.0, 8.0]
    assert best == pytest.approx(np.full(dim, 0.503))
    assert report["hops_rad"] == [100.0]  # one round: the hop lands higher
    hop_rollouts = 4 * 10 + 2 * 100
    assert evaluations == 8 + 8 * 10 + 2 * 100 + hop_rollouts + 2


def test_outside_bin_residuals_measure_the_distance_from_each_read_backs_byte_bin(tmp_path):
    # A jitter-free session of the first hidden robot: its own replay lies inside almost
    # every read-back's bin (the replay starts at the rounded read-back, the robot at the
    # stand pose), the nominal servo far outside; the residual is the distance from the
    # bin's edge, checked by hand on the rounded angles: 0 where the simulated angle
    # rounds to the read's byte.
    truth = servo_sim.BENCH_TRUTHS[0][1]
    log = servo_sim.simulate_session(truth, PLAN, tmp_path / "servos.jsonl", jitter_s=0.0)
    logs = servo_logs.load_servo_logs([log.parent])
    windows = logs.windows
    weights = np.ones(len(windows))
    replay = servo_replay.Replay(logs.mode, servos.DEFAULT_KINEMATICS, 2)
    r = servo_replay.outside_bin_residuals(replay, [truth, Servos()], windows, weights)
    assert r.shape == (2, sum(w.read_q.size for w in windows))
    rms = np.sqrt(np.mean(r**2, axis=1))
    assert rms[0] < 1e-4 < 0.01 < rms[1]
    params = [servo_replay.servo_overrides(c) for c in (truth, Servos())]
    replay.set_candidates(params)
    sim = np.concatenate([s.reshape(2, -1) for s in replay_windows(replay, params, windows)], 1)
    reads = np.concatenate([w.read_q.reshape(-1) for w in windows])
    assert np.all(r[np.isclose(sim, reads[None], atol=1e-9)] == 0.0)
    assert np.all(np.abs(r[~np.isclose(sim, reads[None], atol=1e-9)]) > 0.0)


def test_polish_is_not_pulled_by_a_burst_of_late_reads(tmp_path, monkeypatch):
    # Through the wire a descheduled process delays a few reads of a fast step: the
    # truth's own replay then misses them by tens of mrad (45 on one wire log). Here ten
    # reads of a step show the joints where they were 3 reads (8 ms) earlier. From the
    # hidden truth, the Cauchy polish ends where it ends on the clean log; least squares
    # on the squares is pulled tens of percent away by those ten reads of 8000.
    truth = servo_sim.BENCH_TRUTHS[0][1]
    servo_sim.simulate_session(truth, PLAN, tmp_path / "servos.jsonl", jitter_s=0.0005, seed=1)
    logs = servo_logs.load_servo_logs([tmp_path])
    fitted, _ = servos.split(logs.windows)
    windows = logs.windows[: max(fitted) + 1]
    weights = np.zeros(len(windows))
    weights[fitted] = 1.0
    replay = servo_replay.Replay(
        logs.mode, servos.DEFAULT_KINEMATICS, len(servos.FITTED) + 1, threads=2
    )
    start = servos.to_unit(truth, "shared")

    def kp_error(loss):
        monkeypatch.setattr(servos, "POLISH_LOSS", loss)
        u, _, _ = servos.polish(replay, windows, weights, "shared", start, evaluations=15)
        return servos.gain_errors(servos.from_unit(u, "shared").thigh, truth.thigh)["kp"]

    clean = kp_error("cauchy")
    step = windows[4]
    assert step.kind == "step" and weights[4] == 1.0
    i = int(np.argmax(np.abs(np.diff(step.read_q, axis=0)).max(axis=1)))
    late = step.read_q[i - 3 : i + 7].copy()
    assert np.abs(late - step.read_q[i : i + 10]).max() > 0.05
    step.read_q[i : i + 10] = late
    assert abs(kp_error("cauchy") - clean) < 0.02
    assert abs(kp_error("linear")) > abs(clean) + 0.2


def test_replays_do_not_depend_on_the_threads_nor_on_the_order_of_the_batch(good_log):
    logs = servo_logs.load_servo_logs([good_log])
    windows = logs.windows[:2]
    rng = np.random.default_rng(0)
    params = [
        servo_replay.servo_overrides(servos.from_unit(rng.uniform(0.2, 0.8, 7), "shared"))
        for _ in range(4)
    ]
    out = []
    for threads, order in ((1, params), (2, params), (2, params[::-1])):
        replay = servo_replay.Replay(logs.mode, servos.DEFAULT_KINEMATICS, 4, threads=threads)
        replay.set_candidates(order)
        sim = np.concatenate(replay_windows(replay, order, windows, rounded=False), axis=1)
        out.append(sim if order is params else sim[::-1])
    assert np.array_equal(out[0], out[1]) and np.array_equal(out[0], out[2])


def test_bench_servos_writes_every_case_its_pass_rate_and_provenance(tmp_path):
    # A fit far too short to pass: the pipeline and the record are what is checked here;
    # `bench servos` at its defaults (slow tier, docs/results) judges the recovery.
    out = tmp_path / "servos.json"
    result = cli("bench", "servos", "--short", "--generations", "1", "--restarts", "1",
                 "--population", "4", "--no-polish", "--json", str(out))  # fmt: skip
    assert result.returncode == 0, result.stderr
    doc = json.loads(out.read_text())
    assert doc["kind"] == "dogzilla-gait/bench" and doc["bench"] == "servos"
    assert len(doc["git"]["commit"]) == 40 and doc["date"][:2] == "20"
    assert doc["machine"]["cpu_count"] >= 1 and doc["versions"]["mujoco"]
    assert [r["truth"] for r in doc["results"]] == [name for name, _ in servo_sim.BENCH_TRUTHS]
    assert doc["total"] == 3 and doc["passed"] == sum(r["passed"] for r in doc["results"])
    assert doc["pass_rate"] == doc["passed"] / 3
    assert "within 15 %" in doc["criterion"] and doc["settings"]["polish"] is False
    for row, (_, truth) in zip(doc["results"], servo_sim.BENCH_TRUTHS):
        assert row["kp"][0] == truth.thigh.kp  # the truth the row was judged against
        assert row["rmse_after_rad"] < row["rmse_before_rad"]
    assert f"passed: {doc['passed']} of 3" in result.stdout


def test_bench_servos_refuses_an_existing_json_before_it_fits(tmp_path):
    out = tmp_path / "servos.json"
    out.write_text("{}")
    result = cli("bench", "servos", "--json", str(out))
    assert result.returncode != 0 and "exists already" in result.stderr
    assert out.read_text() == "{}" and "Traceback" not in result.stderr
