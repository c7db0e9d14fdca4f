"""A campaign rerun over a corrupt log records it again and says why: unreadable, not a
changed spec."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from workbench.cli.main import app
from workbench.io import read_frame_table

runner = CliRunner()
CAMPAIGN = 'duration_s = 0.5\ntrack = "oval"\n[[runs]]\nname = "r-{seed}"\nseed = [0, 1]\n'


def test_a_corrupt_log_is_re_recorded_as_unreadable(tmp_path: Path) -> None:
    campaign = tmp_path / "c.toml"
    campaign.write_text(CAMPAIGN)
    out = tmp_path / "logs"
    args = ["simulate", "campaign", str(campaign), "--out", str(out), "-q"]
    assert runner.invoke(app, args).exit_code == 0
    good = (out / "r-0.mcap").read_bytes()
    (out / "r-0.mcap").write_bytes(good[: len(good) // 2])  # cut, as by a full disk
    (out / "r-1.mcap").write_bytes(b"")
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert "2 re-recorded (unreadable)" in again.output
    assert "0 re-recorded (spec changed)" in again.output
    assert (out / "r-0.mcap").read_bytes() == good
    assert read_frame_table(out / "r-1.mcap").n_frames > 0
