"""diagnose plans: the planner's probabilities by the EMV's distance."""

from __future__ import annotations

import pytest

from sb3_corridor import diagnose
from sb3_corridor.evaluation import plans


def test_the_table_names_every_lane_and_the_argmax_share():
    summary = {"model": "m.zip", "t_emv": [20.0, 22.0], "slot_return": [-70.0, -80.0],
               "corridor": None, "lanes": 2, "rows": [
        {"emv_behind": "0-10 m", "rows": 5, "p_yield": 0.9, "p_aggressive": 0.7, "p_hold": 0.05,
         "p_accelerate": 0.05, "p_corridor": [0.49, 0.51], "argmax_lane0": 0.0,
         "acts": 0.6}]}  # fmt: skip
    text = plans.format_summary(summary)
    assert "T_EMV 21.00 s, mean per-slot return -75.0, over 2 episodes" in text
    assert "as evaluation plays it" in text
    assert "its corridor fixed to lane 1" in plans.format_summary({**summary, "corridor": 1})
    assert "| P(lane 0) | P(lane 1) |" in text
    assert "| P(yield) | of it aggressive | P(hold) |" in text
    assert "| 0-10 m | 5 | 0.90 | 0.70 | 0.05 | 0.05 | 0.49 | 0.51 | 0 % | 60 % |" in text


def test_plans_without_a_model_is_one_line(capsys):
    with pytest.raises(SystemExit):
        diagnose.main(["plans"])
    assert "plans: give one or more saved models" in capsys.readouterr().err


@pytest.mark.slow  # real SUMO
def test_the_shipped_maneuver_model_s_heads_are_distributions():
    summary = plans.measure("pretrained:congested-hier-gat", None, [10_001], progress=False)
    assert len(summary["t_emv"]) == 1 and summary["lanes"] == 2
    assert summary["rows"] and sum(r["rows"] for r in summary["rows"]) > 0
    for r in summary["rows"]:
        assert r["p_yield"] + r["p_hold"] + r["p_accelerate"] == pytest.approx(1.0, abs=1e-5)
        assert 0.0 <= r["p_aggressive"] < r["p_yield"]  # the normal yield has the rest
        assert sum(r["p_corridor"]) == pytest.approx(1.0, abs=1e-5)
        assert 0.0 <= r["argmax_lane0"] <= 1.0 and 0.0 <= r["acts"] <= 1.0
    with pytest.raises(ValueError, match="has no planner"):
        plans.measure("heuristic", None, [1], progress=False)
    with pytest.raises(ValueError, match="lane 2 is not one of the 2 lanes"):
        plans.measure("pretrained:congested-hier-gat", None, [1], progress=False, corridor=2)


@pytest.mark.slow
def test_fixing_the_corridor_to_no_rescue_lane_costs_time_and_return():
    """On 2 lanes lane 1 sends every CV right: no rescue lane between the lanes."""
    left = plans.measure("pretrained:congested-hier-gat", None, [10_001], False, corridor=0)
    right = plans.measure("pretrained:congested-hier-gat", None, [10_001], False, corridor=1)
    assert right["t_emv"][0] > left["t_emv"][0] + 5.0
    assert right["slot_return"][0] < left["slot_return"][0]
