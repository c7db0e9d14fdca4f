"""Round-3 probes of `replicate icst2024` (issue #33: N7, N20, N32's --out)."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from cli.main import app
from tests.evaluation.test_icst2024 import write_layout

runner = CliRunner()
DE_FOG = Path("plots/uncertainty/DE/icse20/DAVE2-Track1-Fog/dave2-track1-DE_5.csv")


def _replicate(root: Path, out: Path, *extra: str):
    args = ["replicate", "icst2024", str(root), "--out", str(out), "--no-report", "-q"]
    return runner.invoke(app, [*args, "--confidence", "0.95", *extra])


def test_a_nan_in_a_published_score_trace_is_refused_naming_csv_and_row(tmp_path):
    """N7: evaluate refuses a NaN score; replicate must too (it would bias the threshold): the
    model is left out, as one with an unreadable CSV is, naming the file and row."""
    root = write_layout(tmp_path / "pkg")
    lines = (root / DE_FOG).read_text().splitlines()
    lines[5] = "NaN"  # the fifth score: row 6 of the file, under its header
    (root / DE_FOG).write_text("\n".join(lines) + "\n")
    result = _replicate(root, tmp_path / "out")
    assert result.exit_code == 0, result.output  # the other model is evaluated
    assert "1 models" in result.output and "skipped: dave2-track1-DE_5:" in result.output
    assert f"{root / DE_FOG}: row 6: the score is NaN" in " ".join(result.output.split())
    only_de = _replicate(root, tmp_path / "out2", "--model", "dave2-track1-DE_5")
    assert only_de.exit_code == 1 and "no model could be evaluated" in only_de.output


def test_empty_or_truncated_published_csvs_and_a_missing_folder_are_named(tmp_path):
    """N20: the error names the file (or folder) and what was expected."""
    root = write_layout(tmp_path / "pkg")
    (root / DE_FOG).write_text("")
    empty = _replicate(root, tmp_path / "out")
    assert f"{root / DE_FOG}: empty file" in " ".join(empty.output.split()), empty.output
    (root / DE_FOG).write_text("0\n0.1\n0.2,0.3\n")  # a row with two fields: cut or corrupt
    cut = _replicate(root, tmp_path / "out")
    assert str(root / DE_FOG) in " ".join(cut.output.split()), cut.output
    published = tmp_path / "pub" / "t95"
    published.mkdir(parents=True)
    (published / "dave2-track1-DE_5.csv").write_text("")
    root = write_layout(tmp_path / "pkg2")
    table = _replicate(root, tmp_path / "out", "--published", str(tmp_path / "pub"))
    assert table.exit_code == 1 and str(published / "dave2-track1-DE_5.csv") in table.output
    missing = _replicate(tmp_path / "nowhere", tmp_path / "out")
    assert missing.exit_code == 1 and f"{tmp_path / 'nowhere'}: no such folder" in missing.output


def test_replicate_refuses_an_out_folder_inside_the_package(tmp_path):
    """N32: `--out` into the package's own results folder would mix tables into an input."""
    root = write_layout(tmp_path / "pkg")
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    result = _replicate(root, root / "results" / "35_fps")
    assert result.exit_code == 2, result.output
    assert "inside the replication package" in result.output
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before
