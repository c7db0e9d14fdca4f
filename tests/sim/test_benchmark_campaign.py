"""Campaign v3 (``campaigns/benchmark-v3.toml``): campaign v2's runs unchanged, plus the
``sensor`` set of faults as its comments describe (ramped on two tracks, low-intensity
controls)."""

from __future__ import annotations

from pathlib import Path

from workbench.sim.campaign import load_campaign
from workbench.sim.weather import EFFECTS

CAMPAIGNS = Path(__file__).resolve().parents[2] / "campaigns"
FAULTS = set(EFFECTS) - {"fog", "rain", "snow", "night"}


def _v3() -> dict:
    return {run.name: run for run in load_campaign(CAMPAIGNS / "benchmark-v3.toml")}


def test_v3_keeps_every_v2_run_as_it_was() -> None:
    v3 = _v3()
    assert {run.benchmark for run in v3.values()} == {"workbench-v3"}
    for run in load_campaign(CAMPAIGNS / "benchmark.toml"):
        same = v3[run.name]
        assert (same.role, same.driver_path, same.episode) == (
            run.role,
            run.driver_path,
            run.episode,
        ), run.name


def test_the_sensor_set_ramps_faults_on_two_tracks_beside_low_intensity_controls() -> None:
    v3 = _v3()
    v2 = {run.name for run in load_campaign(CAMPAIGNS / "benchmark.toml")}
    sensor = [run for name, run in v3.items() if name.startswith("sensor-")]
    assert {run.name for run in sensor} == set(v3) - v2  # what v3 adds is the sensor set
    assert sensor and all(run.role == "anomalous" for run in sensor)
    ramps = [run for run in sensor if run.episode.parsed_condition.ramped]
    controls = [run for run in sensor if not run.episode.parsed_condition.ramped]
    assert ramps and controls
    for run in sensor:
        terms = run.episode.parsed_condition.terms
        assert len(terms) == 1 and terms[0].name in FAULTS, run.name
    # each ramp goes from nominal to the full fault, and every ramped fault runs on both tracks
    assert all(
        (t.start, t.end) == (0.0, 1.0) for r in ramps for t in r.episode.parsed_condition.terms
    )
    tracks: dict[str, set[str]] = {}
    for run in ramps:
        tracks.setdefault(run.episode.parsed_condition.name, set()).add(run.episode.track)
    assert len({frozenset(t) for t in tracks.values()}) == 1
    assert all(len(t) == 2 for t in tracks.values())
    # controls: fixed and low, on the same tracks
    assert all(run.episode.parsed_condition.intensity(0.0) <= 0.3 for run in controls)
    assert {run.episode.track for run in controls} <= set().union(*tracks.values())


def test_a_driver_override_drives_the_runs_that_name_no_driver_of_their_own(tmp_path) -> None:
    # the study v3 records the campaign with a DAVE-2 that no monitor contains: the mutants keep
    # theirs, every other run takes the override
    override = tmp_path / "driver.safetensors"
    override.write_bytes(b"")  # resolution only checks that the model is there
    default = _v3()
    swapped = {
        r.name: r for r in load_campaign(CAMPAIGNS / "benchmark-v3.toml", driver=str(override))
    }
    assert swapped.keys() == default.keys()
    for name, run in swapped.items():
        if name.startswith("mutant-"):
            assert run.driver_path == default[name].driver_path
        else:
            assert run.driver_path == override.resolve(), name
            assert run.episode == default[name].episode


def test_simulate_campaign_refuses_a_driver_override_that_is_not_there(tmp_path) -> None:
    from typer.testing import CliRunner

    from workbench.cli.main import app

    missing = tmp_path / "nope.safetensors"
    result = CliRunner().invoke(
        app,
        ["simulate", "campaign", str(CAMPAIGNS / "benchmark-v3.toml"), "--out",
         str(tmp_path / "out"), "--driver", str(missing)],
    )  # fmt: skip
    assert result.exit_code != 0
    assert "nope.safetensors" in result.output and "neither 'expert'" in result.output
    assert not (tmp_path / "out").exists()
