"""Round-3 probes of `report` (issue #33: N26)."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cli.main import app
from tests.report.test_report_sections import _study, tables  # noqa: F401 - the fixture
from workbench.io.tables import write_results

runner = CliRunner()


def test_an_older_or_edited_failsafe_summary_names_what_it_lacks(tables, tmp_path):  # noqa: F811
    """N26: a summary without lead_time_s (an older study) failed with a bare KeyError."""
    results = tmp_path / "results"
    write_results(results, tables, {"command": "test", "config": {}})
    study = _study("slow")
    del study["summary"]["lead_time_s"]
    del study["summary"]["time_to_safe_s"]["max"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(study))
    result = runner.invoke(app, ["report", str(results), "--failsafe", str(old), "--quiet"])
    assert result.exit_code == 1, result.output
    text = " ".join(result.output.split())
    assert f"{old}: its 'summary' lacks lead_time_s.p10" in text
    assert "time_to_safe_s.max" in text and "KeyError" not in text
    assert not (results / "report.md").exists()
