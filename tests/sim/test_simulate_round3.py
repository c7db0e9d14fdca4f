"""Round-3 probes of `simulate` and campaigns (issue #33: N10, N11, N28-N30)."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from cli.main import app
from tests.factories import make_simulation, write_log

runner = CliRunner()


def _simulate(*args: str):
    return runner.invoke(app, ["simulate", "--track", "oval", "--duration", "0.2", "-q", *args])


def test_simulate_refuses_to_replace_an_existing_file_without_force(tmp_path: Path) -> None:
    """N10: an existing log (here a scored one), or a foreign file, is never silently replaced."""
    log = tmp_path / "scored.mcap"
    write_log(log, make_simulation(name="precious", n_frames=4, scores={"s": [0.1] * 4}))
    before = log.read_bytes()
    result = _simulate("--out", str(log))
    assert result.exit_code == 2, result.output
    assert "a workbench log of simulation 'precious'" in result.output
    assert "--force" in result.output and log.read_bytes() == before
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"not a log")
    result = _simulate("--out", str(foreign))
    assert result.exit_code == 2 and "is not a workbench log" in result.output
    assert foreign.read_bytes() == b"not a log"
    forced = _simulate("--out", str(log), "--force")
    assert forced.exit_code == 0, forced.output
    assert log.read_bytes() != before


def _campaign(tmp_path: Path, role: str = "nominal", benchmark: str = "b1") -> list[str]:
    campaign = tmp_path / "c.toml"
    campaign.write_text(
        f'duration_s = 0.3\ntrack = "oval"\nbenchmark = "{benchmark}"\n'
        f'[[runs]]\nname = "r"\nrole = "{role}"\n'
    )
    return ["simulate", "campaign", str(campaign), "--out", str(tmp_path / "logs"), "-q"]


def test_a_resumed_campaign_re_records_a_log_whose_role_or_benchmark_changed(tmp_path: Path):
    """N2: the log's role and benchmark are the campaign's, not those of an earlier version."""
    from workbench.io import LogReader

    assert runner.invoke(app, _campaign(tmp_path)).exit_code == 0
    for role, benchmark in (("anomalous", "b1"), ("anomalous", "b2")):
        again = runner.invoke(app, _campaign(tmp_path, role, benchmark))
        assert again.exit_code == 0, again.output
        assert "0 already there" in again.output and "1 re-recorded" in again.output
        with LogReader(tmp_path / "logs" / "r.mcap") as log:
            info = log.simulation()
        assert (info.role, info.benchmark) == (role, benchmark)
    same = runner.invoke(app, _campaign(tmp_path, "anomalous", "b2"))
    assert "1 already there" in same.output


def _damage_a_chunk_crc(path: Path) -> None:
    from workbench.io import LogReader

    with LogReader(path) as log:
        chunk = min(log._summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    crc_at = chunk.chunk_start_offset + 1 + 8 + 8 + 8 + 8  # opcode, length, times, size
    raw = bytearray(path.read_bytes())
    raw[crc_at : crc_at + 4] = bytes(b ^ 0xFF for b in raw[crc_at : crc_at + 4])
    path.write_bytes(bytes(raw))


def test_a_resumed_campaign_re_records_a_log_with_a_damaged_chunk(tmp_path: Path) -> None:
    """N3: a chunk whose CRC does not match makes the log unreadable, not complete."""
    from workbench.io import read_frame_table

    args = _campaign(tmp_path)
    assert runner.invoke(app, args).exit_code == 0
    log = tmp_path / "logs" / "r.mcap"
    good = log.read_bytes()
    _damage_a_chunk_crc(log)
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert "1 re-recorded (unreadable)" in again.output and "0 already there" in again.output
    assert log.read_bytes() == good and read_frame_table(log).n_frames > 0
