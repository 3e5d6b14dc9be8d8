"""``deploy --policy POLICY.npz --vx/--vy/--yaw-rate/--duration | --path``: a command policy's
run, everything checked before the port opens, then :func:`~.loop.run_command_loop`.

Before any byte: the policy file (schema; a ``DogzillaCommand-v0`` policy acting every half
cycle at 20 ms on the command gait's action and the observation the driver builds; its
model hash against this install's, with ``--calibration`` that robot's model), the request
(no gait file, feet, no ``--log``, the policy's own period), the schedule (every path
segment finite with a positive duration, every command inside the policy's command box),
the ramps of the nominal gaits, and the link budget of a tick.
"""

from __future__ import annotations

from typing import Any, List, Optional

from dogzilla_gait.deploy.closed_loop.plan import budget_lines, require_observable
from dogzilla_gait.deploy.command_loop.loop import run_command_loop
from dogzilla_gait.deploy.command_loop.plan import (
    IMU_READS,
    PERIOD_S,
    CommandPlan,
    command_box,
    command_tick_budget,
    plan_command_loop,
    require_in_box,
)
from dogzilla_gait.deploy.replay.on_robot import deploy_on_robot, say, warn
from dogzilla_gait.deploy.replay.request import DeployRequest
from dogzilla_gait.deploy.steering.deploy import refuse_commands_beside_path
from dogzilla_gait.deploy.steering.schedule import Segment, check_duration, load_path
from dogzilla_gait.deploy.wire import protocol
from dogzilla_gait.errors import ArtifactError, ConfigError, ParameterError
from dogzilla_gait.policies import command_gait
from dogzilla_gait.policies.actor_net import ActorPolicy
from dogzilla_gait.policies.steer import Twist


def request_segments(request: DeployRequest) -> List[Segment]:
    """The schedule the request asks: its path file, or one command for a duration.

    Raises:
        ConfigError: a path together with a command or a length.
        ParameterError: a bad path, command or length (the segment named).
    """
    if request.path:
        refuse_commands_beside_path(request)
        return load_path(request.path)
    try:
        twist = Twist(request.speed_mps or 0.0, request.vy_mps or 0.0, request.wz_radps or 0.0)
    except ParameterError as exc:
        raise ParameterError(f"the command: {exc.cause}", exc.fix) from None
    if request.duration_s is not None:
        duration = check_duration(request.duration_s, "--duration")
    else:
        cycles = 1.0 if request.cycles is None else request.cycles
        duration = check_duration(cycles * command_gait.PERIOD_S, "--cycles")
    return [Segment(twist, duration)]


def refuse_unrunnable(request: DeployRequest) -> None:
    """Refuse what a command policy cannot run with (one line: cause and fix)."""
    if request.gait:
        raise ConfigError(
            f"a command policy walks its own gait; {request.gait} cannot go with it",
            f"drop {request.gait}: deploy --policy {request.policy} --vx V --duration S",
        )
    if request.command != "feet":
        raise ConfigError(
            "a command policy sets foot targets (LEG_POS); --command motors cannot carry them",
            "drop --command motors",
        )
    if request.log:
        raise ConfigError(
            "--log records an open-loop replay; a command policy decides every half cycle",
            "drop --log",
        )
    if request.period_s is not None and abs(request.period_s - PERIOD_S) > 1e-9:
        raise ParameterError(
            f"--period {request.period_s:g}: the command policy streams at {PERIOD_S:g} s, "
            "the period it was trained at",
            "drop --period",
        )


def check_model(policy: ActorPolicy, calibration: Any, allow_mismatch: bool) -> None:
    """The policy's model hash against this install's (``--calibration``'s model if given)."""
    from dogzilla_gait.policies.actor import check_model_hash
    from dogzilla_gait.policies.gait_file import model_hash

    try:
        current = model_hash() if calibration is None else model_hash(calibration=calibration)
    except ArtifactError as exc:
        warn(f"cannot compute this install's model hash ({exc.cause}): policy not checked")
        return
    check_model_hash(policy, current, allow_mismatch)
    if policy.model_hash not in (None, current):
        warn(f"the policy was trained on model {policy.model_hash}: running anyway")


def latency_of(calibration: Any) -> float:
    """The command latency the observation reports, s: the calibration's servo delay when
    it has one, else 0 (the nominal world's)."""
    servos = getattr(calibration, "servos", None)
    return float(servos.delay_s) if servos is not None else 0.0


def deploy_command_policy(request: DeployRequest, calibration: Any = None) -> int:
    """``deploy --policy POLICY.npz`` of a command policy: checked (module doc), then run.

    Returns:
        The exit status (:func:`~dogzilla_gait.deploy.replay.on_robot.deploy_on_robot`).

    Raises:
        DogzillaError: whatever is refused, before the port is opened.
    """
    from dogzilla_gait.policies.actor import load_policy

    if request.policy is None:
        raise ConfigError("no policy file given", "pass --policy POLICY.npz")
    policy = load_policy(request.policy)
    box = command_box(policy)
    refuse_unrunnable(request)
    segments = request_segments(request)
    require_in_box(segments, box, request.path or "the command")
    check_model(policy, calibration, request.allow_model_mismatch)
    latency = latency_of(calibration)

    def make_plan(stance_mm: Any = (0.0, 0.0, 105.0)) -> CommandPlan:
        return plan_command_loop(
            policy,
            segments,
            ramp_s=request.ramp_s,
            stance_mm=stance_mm,
            latency_s=latency,
            calibration=calibration,
            heading_hold=request.heading_hold,
        )

    plan = make_plan()  # checked before any port is opened
    print(_policy_line(request, policy, plan, segments))
    budget = command_tick_budget(plan, request.write_mode, request.per_byte, protocol.BAUDRATE)
    for line in budget_lines(budget, IMU_READS):
        say(line)
    require_observable(budget, IMU_READS)
    if request.dry_run:
        print("dry run: the policy's targets depend on what it reads; port not opened")
        return 0
    return deploy_on_robot(request, make_plan, calibration, run=run_command_loop)


def _policy_line(
    request: DeployRequest, policy: ActorPolicy, plan: CommandPlan, segments: List[Segment]
) -> str:
    """Which policy walks which schedule, and how."""
    first = segments[0].twist
    what = (
        f"{len(segments)} path segments from {request.path}"
        if request.path
        else f"vx {first.vx_mps:g} m/s, vy {first.vy_mps:g} m/s, yaw rate {first.wz_radps:g} rad/s"
    )
    return (
        f"policy {request.policy}: {policy.metadata['env_id']}, {len(policy.obs_fields)} "
        f"observations, {len(policy.action_fields)} actions, one decision every half cycle "
        f"({command_gait.HALF_S:g} s); {what}: {plan.n_halves} half cycles, {plan.n_samples} "
        f"samples every {plan.period_s * 1000:.0f} ms with ramps of {plan.n_ramp}; "
        f"latency observed {plan.latency_s * 1000:.0f} ms"
    )


def is_command_policy_file(path: Optional[str]) -> bool:
    """Whether the policy file at ``path`` acts every half cycle (False: none, or another
    kind; a file that does not load is reported by whoever loads it next)."""
    from dogzilla_gait.deploy.command_loop.plan import is_command_policy
    from dogzilla_gait.policies.actor import load_policy

    if not path:
        return False
    try:
        return is_command_policy(load_policy(path))
    except ArtifactError:
        return False
