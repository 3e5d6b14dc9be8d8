"""Every row of the committed fast gait table is a gait deploy will send at its period."""

from __future__ import annotations

import pytest
from conftest import REPO

from dogzilla_gait import cli
from dogzilla_gait.deploy.replay.plan import check_plan, plan_replay
from dogzilla_gait.deploy.wire.frames import continuity_violations, sent_targets
from dogzilla_gait.policies.gait_file import load_gait_file

FAST_GAITS = REPO / "configs" / "gaits" / "fast.json"
TABLE = load_gait_file(FAST_GAITS)


@pytest.mark.parametrize("speed", TABLE.speeds)
def test_every_row_passes_the_deploy_checks_at_its_sample_period(speed, capsys):
    params = TABLE.params_for_speed(speed)
    period = TABLE.sample_period_s
    # 4 s of gait: a cycle is not a whole number of samples, so the samples meet the
    # swing at many phases; the ramps in and out are checked too
    plan = plan_replay(params, period, duration_s=4.0)
    assert check_plan(plan) == []
    # ... and the bytes as sent (LEG_POS resolution) are still steps the servos follow
    assert continuity_violations(*sent_targets(plan.frames()), period) == []
    args = ["deploy", str(FAST_GAITS), "--dry-run", "--speed", str(speed), "--duration", "4"]
    assert cli.main(args + ["--period", str(period)]) == 0
    assert "all within the limits" in capsys.readouterr().out
