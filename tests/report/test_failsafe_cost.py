"""The fail-safe's cost table, the monitor's verdict against the reference triggers, the curve."""

from __future__ import annotations

from workbench.report.failsafe_cost import (
    arm_label,
    compare,
    cost_cells,
    cost_figure,
    cost_table,
    goal_verdict,
    verdicts,
)


def _summary(trigger="monitor", prevented=0.9, share=0.1, per_km=0.1, fallback="lanekeeper"):
    return {
        "mode": "handover", "fallback": fallback, "calibration_method": "gamma",
        "confidence": 0.999, "trigger": trigger, "condition_level": 0.7,
        "handover_share_target": 0.3, "prevented": round(20 * prevented),
        "failures_without": 20, "prevented_fraction": prevented, "nominal_interventions": 1,
        "nominal_interventions_per_km": per_km, "nominal_km": 10.0,
        "nominal_interventions_per_km_ci95": [0.0025, 0.557],
        "anomalous_failing": {"handover_share": 0.5},
        "anomalous_failure_free": {
            "runs": 10, "km": 4.0, "interventions": 8, "interventions_per_km": 2.0,
            "handover_share": share, "added_time_share": 0.25, "autonomy_ratio": 0.8,
        },
        "alarm_to_failure_s": {
            "p50": 12.0, "p90": 30.0, "max": 41.5, "alarm_on_from_start": 2,
            "no_alarm_at_onset": 1,
        },
    }  # fmt: skip


def test_labels_name_the_trigger_and_mark_the_expert_privileged():
    assert arm_label(_summary()) == "handover lanekeeper, monitor gamma 0.999"
    assert arm_label(_summary("condition")) == "handover lanekeeper, condition >= 0.70"
    assert arm_label(_summary("random", fallback="expert")) == (
        "handover expert, privileged (ground truth), random 0.30"
    )


def test_cost_cells_read_the_outcome_groups():
    cells = dict(zip(cost_table([_summary()]).columns, cost_cells(_summary()), strict=True))
    assert cells["prevented"] == "18 of 20 (90 %)"
    assert cells["failing runs: handover share"] == "50 %"
    assert cells["failure-free runs (km)"] == "10 (4.00)"
    assert cells["failure-free interventions (/km)"] == "8 (2.00)"
    assert cells["failure-free added time"] == "+25 %"
    nominal = cells["nominal interventions in km (/km; 95 % interval)"]
    assert nominal == "1 in 10.0 (0.10; 0.00-0.56)"
    assert cells["alarm to failure s p50/p90/max (on from start; none at onset)"] == (
        "12.0/30.0/41.5 (2; 1)"
    )


def test_the_goal_needs_every_part_and_the_lanekeeper():
    assert goal_verdict(_summary()) == "met"
    assert goal_verdict(_summary(prevented=0.89, share=0.11)) == (
        "missed: prevented, handover share"
    )
    assert goal_verdict(_summary(per_km=0.3, fallback="expert")) == (
        "missed: nominal /km, not the lanekeeper"
    )
    # no nominal driving: that part is unknown, not met
    assert goal_verdict(_summary(per_km=None)) == "missed: nominal /km not measured"


def test_a_monitor_beats_a_reference_only_at_equal_or_lower_cost():
    monitor = _summary(prevented=0.9, share=0.30)
    assert compare(monitor, _summary("random", 0.5, 0.33)).startswith("beats it at equal")
    assert compare(monitor, _summary("random", 0.95, 0.27)).startswith("loses to it at equal")
    assert compare(monitor, _summary("random", 0.9, 0.30)).startswith("ties it")
    assert compare(monitor, _summary("condition", 0.8, 0.60)).startswith("beats it: as much")
    assert compare(monitor, _summary("condition", 0.95, 0.10)).startswith("loses to it: as much")
    # more prevented, but for more handover: no verdict without the reference at that share
    assert compare(monitor, _summary("condition", 0.5, 0.05)).startswith("not comparable")
    undefined = {**_summary("random"), "anomalous_failure_free": {"handover_share": None}}
    assert compare(monitor, undefined).startswith("not comparable (a share")


def test_verdicts_pair_each_monitor_with_the_references_of_its_mode_and_fallback():
    lines = verdicts(
        [_summary(), _summary("random"), _summary("condition", fallback="expert"), _summary()]
    )
    assert len(lines) == 2 and all("against handover lanekeeper, random" in x for x in lines)


def test_cost_figure_is_a_png():
    png = cost_figure([_summary(), _summary("random", 0.4, 0.3), {"mode": "slow"}])
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
