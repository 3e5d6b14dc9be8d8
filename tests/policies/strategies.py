"""Hypothesis strategies shared by the gait tests."""

from __future__ import annotations

from hypothesis import strategies as st

from dogzilla_gait.policies.gait import GaitParams


@st.composite
def gait_params(draw, min_period_s: float = 0.4, phase_orders=("walk",)):
    """Any valid gait: both gaits, both swing shapes; the discontinuous gait walks only."""
    gait = draw(st.sampled_from(["continuous", "discontinuous"]))
    orders = ("walk",) if gait == "discontinuous" else tuple(phase_orders)
    order = orders[0] if len(orders) == 1 else draw(st.sampled_from(orders))
    zn = draw(st.floats(75, 115))
    return GaitParams(
        xs_mm=draw(st.floats(-35, 35)),
        xg_mm=draw(st.floats(-35, 35)),
        ys_mm=draw(st.floats(-18, 18)),
        yg_mm=draw(st.floats(-18, 18)),
        zn_mm=zn,
        zm_mm=draw(st.floats(0, zn - 75)),
        beta=draw(st.floats(0.76 if gait == "discontinuous" else 0.5, 0.95)),
        period_s=draw(st.floats(min_period_s, 8.0)),
        gait=gait,
        shape=draw(st.sampled_from(["rectangle", "ellipse"])),
        phase_order=order,
    )
