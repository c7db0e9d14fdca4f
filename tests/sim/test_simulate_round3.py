"""Round-3 probes of `simulate` and campaigns (issue #33: N10, N11, N28-N30)."""

from __future__ import annotations

from pathlib import Path

import pytest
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


def _campaign_file(tmp_path: Path, body: str) -> list[str]:
    campaign = tmp_path / "c.toml"
    campaign.write_text('duration_s = 0.2\ntrack = "oval"\n' + body)
    return ["simulate", "campaign", str(campaign), "--out", str(tmp_path / "logs"), "-q"]


def test_a_frame_rate_below_one_fps_is_refused(tmp_path: Path) -> None:
    """N11: --fps 1e-9 would run 10^12 physics steps at full CPU."""
    single = _simulate("--fps", "1e-9", "--out", str(tmp_path / "x.mcap"))
    assert single.exit_code == 2 and "fps must be a finite number >= 1" in single.output
    many = runner.invoke(app, _campaign_file(tmp_path, "[[runs]]\nfps = 0.5\n"))
    assert many.exit_code == 2 and "fps must be a finite number >= 1, got 0.5" in many.output
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ("[[runs]]\nseed = -1\n", "seed must be an integer >= 0, got -1"),
        ('[[runs]]\nexpert_noise = "abc"\n', "expert_noise must be a number, got 'abc'"),
        ("[[runs]]\nname = 5\n", "name must be a text template, got 5"),
        ('[[runs]]\nlaps = "two"\n', "laps must be a number, got 'two'"),
        ("[[runs]]\nduration_s = false\n", "duration_s must be a number, got False"),
        ("[[runs]]\nlaps = true\n", "laps must be a number, got True"),
        ("[[runs]]\njpeg_quality = 50.5\n", "jpeg_quality must be an integer in [1, 100]"),
        ("[[runs]]\nspeed = 1e6\n", "speed must be at most 60 m/s"),
        ('[[runs]]\nname = ".."\n', "run name '..' would be a hidden file"),
        ('[[runs]]\nname = ""\n', "name template is empty"),
        ('[[runs]]\nname = "{seed.__class__}"\n', "bad name template '{seed.__class__}'"),
        (f'[[runs]]\nname = "{"r" * 256}"\n', "run name of 256 bytes is too long"),
    ],
)
def test_campaign_values_are_checked_before_any_run_is_driven(tmp_path: Path, body, says):
    """N17, N28, N29: each bad value is a usage error naming the key, before driving."""
    result = runner.invoke(app, _campaign_file(tmp_path, body))
    assert result.exit_code == 2, result.output
    assert says in " ".join(result.output.split()), result.output
    assert "Traceback" not in result.output and not (tmp_path / "logs").exists()


def test_a_campaign_file_that_is_not_text_or_is_a_folder_is_named(tmp_path: Path) -> None:
    """N17: a non-UTF-8 TOML and a folder given as the file."""
    binary = tmp_path / "c.toml"
    binary.write_bytes(b'[[runs]]\nname = "\xff\xfe"\n')
    result = runner.invoke(app, ["simulate", "campaign", str(binary), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and f"{binary}: not a UTF-8 text file" in result.output
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    result = runner.invoke(app, ["simulate", "campaign", str(folder), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and f"{folder}: is a folder" in result.output


def test_a_safe_speed_not_below_the_cruise_speed_is_refused(tmp_path: Path) -> None:
    """N28: a fail-safe that 'slows down' to the cruise speed or above does nothing."""
    result = _simulate(
        "--speed", "5", "--monitor", "mc_dropout", "--calibration", str(tmp_path),
        "--failsafe", "slow", "--safe-speed", "6", "--out", str(tmp_path / "x.mcap"),
    )  # fmt: skip
    assert result.exit_code == 2, result.output
    assert "--safe-speed 6 must be below the cruise speed 5 m/s" in result.output


def test_the_monitor_line_says_how_many_frames_were_monitored(capsys) -> None:
    """N30: '0 alarms over 0 frames' read as if no frame had been monitored."""
    from types import SimpleNamespace

    from cli.simulate import _print_run
    from workbench.monitoring.online import MonitorConfig, MonitorReport

    report = MonitorReport(label="mcd", frames=120, alarms=0, alarm_frames=0)
    online = SimpleNamespace(label="mcd", report=report, config=MonitorConfig(0.5))
    episode = SimpleNamespace(frames=120, laps=1.0, failures=0, mean_abs_cte=0.1, truncated=False)
    _print_run(None, SimpleNamespace(episode=episode, seconds=1.0, fps=120.0), [online], 0.99)
    printed = " ".join(capsys.readouterr().out.split())
    assert "0 alarms (0 of 120 monitored frames in alarm)" in printed
