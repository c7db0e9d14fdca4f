"""scripts/answer_side_by_side.py: the report's answer of two evaluations in adjacent rows, with
the claims verdict."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from tests.report.study_factories import study_frames, write_study

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location(
        "answer_side_by_side", ROOT / "scripts" / "answer_side_by_side.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_two_evaluations_side_by_side(tmp_path, capsys):
    script = _script()
    v3 = write_study(tmp_path / "v3", bootstrap=50)
    v2 = write_study(tmp_path / "v2", study_frames().drop("score:de5_seed1"), bootstrap=50)
    assert script.main([str(v3), str(v2), "--names", "v3", "v2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| method | evaluation | kind | level | F3 % [95 % CI] |")
    rows = [line.strip("| ").split(" | ") for line in lines[2:]]
    keys = [(r[0], r[1]) for r in rows]
    # each method's rows adjacent, in the first evaluation's order; de5_seed1 is v3's alone
    assert keys[:2] == [("`de5`", "v3"), ("`de5`", "v2")]
    assert ("`de5_seed1`", "v3") in keys and ("`de5_seed1`", "v2") not in keys
    verdict = {(r[0], r[1]): r[-1] for r in rows}
    assert verdict[("`de5`", "v2")] == "yes" and verdict[("`mcd_s32`", "v3")] == "no"
    assert verdict[("`always_anomalous`", "v3")] == "-"
    de5 = rows[0]
    assert de5[4].count("[") == 1 and de5[6].startswith("1 s: ") and de5[7] == "not measured"


def test_names_must_match_the_folders(tmp_path):
    with pytest.raises(SystemExit):
        _script().main([str(tmp_path / "a"), "--names", "x", "y"])
