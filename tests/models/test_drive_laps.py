"""The shipped nominal DAVE-2 drives three laps of the default track at cruising speed without a
failure (closed loop in the built-in simulator, ~2,800 frames)."""

from __future__ import annotations

from pathlib import Path

import pytest

MEMBER = (
    Path(__file__).resolve().parents[2]
    / "sample_logs"
    / "models"
    / "dave2-de5"
    / "member_00.safetensors"
)


@pytest.mark.slow
@pytest.mark.skipif(
    not MEMBER.exists(), reason="sample_logs/models not generated (scripts/make_sample_logs.sh)"
)
def test_nominal_dave2_drives_three_laps_without_failure():
    from workbench.pipeline.train import drive_check

    check = drive_check(MEMBER, laps=3, track="lake", condition="nominal", seed=0)
    assert check.laps >= 3.0
    assert check.failures == 0, f"failures at frames {check.failure_frames}"
    assert check.mean_abs_cte < 0.5
