"""Round-3 probes of choosing a calibrated threshold (issue #33: N18, N24's protocol list)."""

from __future__ import annotations

import pytest

from tests.evaluation.test_calibration import _table
from workbench.errors import CalibrationError
from workbench.evaluation import calibrated_threshold


def test_a_folder_of_other_scorers_says_which_scorers_it_has():
    """N18: 'calibrated for benchmarks none; choose one with --calibration-benchmark' sent the
    user after a benchmark when the scorer was the problem."""
    row = {"benchmark": "b", "confidence": 0.9, "threshold": 1.0, "protocol": "corrected"}
    table = _table([{**row, "scorer": "mcd"}, {**row, "scorer": "de"}])
    with pytest.raises(CalibrationError) as caught:
        calibrated_threshold(table, "thirdeye", 0.9, where="results")
    message = str(caught.value)
    assert "no thresholds of scorer 'thirdeye'" in message and "scorer(s) de, mcd" in message
    assert "--calibration-benchmark" not in message


def test_asking_for_a_protocol_the_table_lacks_lists_the_protocols_it_has():
    """N24: '--protocol icst2024' on corrected-only results listed the very threshold asked
    for among the available ones (same scorer, benchmark and level, another protocol)."""
    row = {"scorer": "mcd", "benchmark": "b", "confidence": 0.9, "threshold": 1.0}
    table = _table([{**row, "protocol": "corrected"}])
    with pytest.raises(CalibrationError) as caught:
        calibrated_threshold(table, "mcd", 0.9, protocol="icst2024")
    message = str(caught.value)
    assert "protocol icst2024 (available: mcd/b@0.9 (corrected))" in message
