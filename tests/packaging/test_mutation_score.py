"""scripts/mutation.py: the score `make mutation` prints, read from mutmut's result files."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location("mutation", ROOT / "scripts" / "mutation.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _meta(path: Path, codes: dict[str, int | None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"exit_code_by_key": codes, "durations_by_key": {}}))


def test_score_per_module_and_overall(tmp_path):
    mutation = _script()
    # exit codes: 1 a failing test, 36 a timeout (both killed), 0 survived, 33 no test
    _meta(tmp_path / "pkg" / "a.py.meta", {"a.x__mutmut_1": 1, "a.x__mutmut_2": 36})
    _meta(tmp_path / "pkg" / "b.py.meta", {"b.y__mutmut_1": 1, "b.y__mutmut_2": 0, "b.z": 33})
    per_module = mutation.collect(tmp_path)
    assert per_module["pkg/a.py"] == {"killed": 2}
    assert per_module["pkg/b.py"] == {"killed": 1, "survived": 1, "no tests": 1}
    lines = mutation.report(per_module).splitlines()
    assert lines[1].split()[:4] == ["pkg/a.py", "2", "2", "100.0"]
    assert lines[-1] == "mutation score: 3 killed of 5 (60.0 %)"
    assert mutation.survivors(tmp_path) == ["b.y__mutmut_2: survived", "b.z: no tests"]
