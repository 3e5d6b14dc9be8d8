"""The evaluation's own numbers: what a gait keeps in randomised worlds; the text tables."""

from __future__ import annotations

import pytest

from dogzilla_gait.evaluation import report as rep


def test_robustness_ratios():
    nominal = {"mean_speed_mps": 0.10, "stability_margin_mean_m": 0.020}
    randomised = {
        "mean_speed_mps": 0.08,
        "stability_margin_mean_m": 0.015,
        "falls": 1,
        "episodes": 4,
    }
    rob = rep.robustness(nominal, randomised)
    assert rob["speed_kept"] == pytest.approx(0.8)
    assert rob["margin_kept"] == pytest.approx(0.75)
    assert rob["margin_change_m"] == pytest.approx(-0.005)
    assert (rob["falls"], rob["episodes"]) == (1, 4)
    unstable = rep.robustness(dict(nominal, stability_margin_mean_m=-0.01), randomised)
    assert unstable["margin_kept"] is None  # no ratio of a negative margin


def test_page_escapes_what_it_is_given():
    from dogzilla_gait.evaluation.html import render_html

    row = {"target_speed_mps": 0.1, "condition": "nominal", "flags": ["a <b> & 'c'"]}
    evaluation = rep.Evaluation(report={"settings": {}, **row}, rows=[row], traces=[])
    page = render_html(evaluation, {}, title="gait <script>alert(1)</script>")
    assert "<script>alert" not in page
    assert "gait &lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "a &lt;b&gt; &amp; &#39;c&#39;" in page  # a flag is text, not markup
