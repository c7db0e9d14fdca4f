"""Recording runs: the log contract, determinism, monitors, the CLI and resumable campaigns."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from workbench.cli.main import app
from workbench.io import LogReader, channels, read_frame_table
from workbench.pipeline.simulate import simulate, simulate_campaign
from workbench.sim.campaign import RunSpec, load_campaign
from workbench.sim.drivers import ConstantDriver
from workbench.sim.episode import EpisodeSpec
from workbench.sim.observation import Observation

runner = CliRunner()


def _run(name: str = "r", **episode: object) -> RunSpec:
    spec = EpisodeSpec(**{"track": "oval", "duration_s": 1.5, **episode})
    return RunSpec(name, "test", "nominal", "expert", spec)


def test_log_follows_the_contract(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    result = simulate(_run(condition="fog:ramp(0,1)"), out)
    assert result.episode is not None and result.episode.frames == 30
    with LogReader(out) as reader:
        info = reader.simulation()
        topics = reader.topics()
        frames = next(reader.iter_camera(batch_size=4)).decode()
        episode_record = reader.metadata()["episode"]
    assert (info.origin, info.simulator, info.track, info.condition) == (
        "workbench-sim",
        "workbench-lanekeeping",
        "oval",
        "fog:ramp(0,1)",
    )
    assert (info.driving_model, info.seed, info.fps) == ("expert", 0, 20.0)
    assert info.extra["spec"]["duration_s"] == 1.5 and len(info.extra["spec_hash"]) == 64
    for topic in (
        channels.CAMERA,
        channels.STEERING,
        channels.THROTTLE,
        channels.SPEED,
        channels.CTE,
        channels.OFF_TRACK,
        channels.LATERAL_SPEED,
    ):
        assert topics[topic].message_count == 30
    assert topics[channels.CONDITION].message_count == 30  # ramped: every frame
    assert frames.shape == (4, 160, 320, 3)
    assert episode_record["failures"] == "0" and episode_record["frames"] == "30"
    table = read_frame_table(out).df
    assert table.height == 30
    assert table["t_ns"].to_list()[:3] == [0, 50_000_000, 100_000_000]
    lateral = table["lateral_speed"].to_numpy()
    assert np.isfinite(lateral).all() and np.abs(lateral).max() < 1.0  # rolling, not sliding
    intensity = table["condition_intensity"].to_numpy()
    assert (
        intensity[0] == 0.0
        and intensity[-1] == pytest.approx(1.0)
        and np.all(np.diff(intensity) > 0)
    )


def test_fixed_condition_is_logged_once(tmp_path: Path) -> None:
    out = tmp_path / "fog.mcap"
    simulate(_run(condition="fog:0.4", duration_s=0.5), out)
    with LogReader(out) as reader:
        messages = list(reader.iter_json(channels.CONDITION))
    assert messages == [(0, {"name": "fog", "intensity": 0.4})]
    assert read_frame_table(out).df["condition_intensity"].to_list() == [0.4] * 10


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    digests = []
    for folder in ("a", "b"):
        out = tmp_path / folder / "run.mcap"
        simulate(_run(condition="snow:0.5+night:0.3", seed=7, duration_s=1.0), out)
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
    assert digests[0] == digests[1]
    other = tmp_path / "c" / "run.mcap"
    simulate(_run(condition="snow:0.5+night:0.3", seed=8, duration_s=1.0), other)
    assert hashlib.sha256(other.read_bytes()).hexdigest() != digests[0]


def test_failures_are_logged_as_off_track_edges(tmp_path: Path) -> None:
    out = tmp_path / "hard.mcap"
    result = simulate(_run(duration_s=8.0), out, driver=ConstantDriver(1.0, name="hard-right"))
    table = read_frame_table(out).df
    flags = table["off_track"].to_numpy()
    onsets = np.flatnonzero(flags[1:] & ~flags[:-1]) + 1
    assert result.episode is not None and result.episode.failures == len(onsets) >= 2
    assert list(onsets) == list(result.episode.failure_frames)
    assert read_frame_table(out).simulation.driving_model == "hard-right"


def test_monitor_logs_into_the_run(tmp_path: Path) -> None:
    class Scorer:
        def start(self, spec, log) -> None:
            self.log = log

        def on_step(self, obs: Observation, steering: float) -> None:
            self.log.score("fake", obs.t_ns, float(obs.image.mean()))

        def finish(self) -> None:
            pass

    out = tmp_path / "monitored.mcap"
    simulate(_run(duration_s=0.5), out, monitors=[Scorer()])
    table = read_frame_table(out).df
    assert table["score:fake"].null_count() == 0 and table.height == 10


def test_cli_single_run(tmp_path: Path) -> None:
    out = tmp_path / "cli.mcap"
    result = runner.invoke(
        app,
        [
            "simulate",
            "--track",
            "oval",
            "--duration",
            "1",
            "--condition",
            "night",
            "--seed",
            "3",
            "--out",
            str(out),
            "--quiet",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "20 frames" in result.output
    info = read_frame_table(out).simulation
    assert (info.name, info.role, info.condition, info.seed) == ("cli", "anomalous", "night:1", 3)


class _ThreadsSeen:
    """A driver that notes torch's CPU thread count at every step (and steers straight)."""

    name = "threads-seen"
    sha256 = ""

    def __init__(self) -> None:
        self.seen: set[int] = set()

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs: Observation) -> float:
        import torch

        self.seen.add(torch.get_num_threads())
        return 0.0


def test_a_model_driven_run_uses_one_torch_thread_unless_told(tmp_path: Path) -> None:
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)  # what torch would take on its own on a 2-core machine
    try:
        one = _ThreadsSeen()
        simulate(_run(duration_s=0.2), tmp_path / "one.mcap", driver=one)
        assert one.seen == {1} and torch.get_num_threads() == 2  # restored after the run
        two = _ThreadsSeen()
        simulate(_run(duration_s=0.2), tmp_path / "two.mcap", driver=two, threads=2)
        assert two.seen == {2}
    finally:
        torch.set_num_threads(before)


def test_threads_below_one_are_a_usage_error(tmp_path: Path) -> None:
    single = runner.invoke(app, ["simulate", "--threads", "0", "--out", str(tmp_path / "x.mcap")])
    campaign = tmp_path / "c.toml"
    campaign.write_text('[[runs]]\ntrack = "oval"\nduration_s = 0.2\n')
    many = runner.invoke(
        app, ["simulate", "campaign", str(campaign), "--out", str(tmp_path / "c"), "--threads", "0"]
    )
    for result in (single, many):
        assert result.exit_code == 2 and "--threads must be at least 1, got 0" in result.output
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "c").exists()


def test_campaign_errors_print_the_file_s_own_words(tmp_path: Path) -> None:
    """`[[runs]]` in a message is text, not rich markup (it used to print as `[]`)."""
    campaign = tmp_path / "typo.toml"
    campaign.write_text("[[runs]]\ntypo_key = 1\n")
    result = runner.invoke(app, ["simulate", "campaign", str(campaign), "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert "[[runs]] #1: unknown key(s) typo_key" in result.output


def test_cli_rejects_bad_input(tmp_path: Path) -> None:
    bad = runner.invoke(
        app, ["simulate", "--track", "monza", "--out", str(tmp_path / "x.mcap"), "-q"]
    )
    assert bad.exit_code == 2 and "unknown track 'monza'" in bad.output  # a bad option value
    mixed = runner.invoke(
        app, ["simulate", "--track", "lake", "campaign", "c.toml", "--out", str(tmp_path)]
    )
    assert mixed.exit_code == 2 and "--track" in mixed.output


CAMPAIGN = """
benchmark = "bench"
duration_s = 0.5
track = "oval"

[[runs]]
name = "nominal-s{seed}"
seed = [0, 1]

[[runs]]
name = "{driver}-{condition}"
driver = "models/fake"
condition = ["fog:0.5", "night"]
role = "anomalous"
"""


class FakeModelDriver:
    """Stands in for a trained network: steers from the image's left-right brightness balance."""

    def __init__(self, path: Path) -> None:
        self.name = Path(path).name
        self.sha256 = hashlib.sha256(Path(path).read_bytes()).hexdigest()

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs: Observation) -> float:
        assert obs.image is not None and obs.image.shape == (160, 320, 3)
        left, right = obs.image[80:, :160].mean(), obs.image[80:, 160:].mean()
        return float(np.clip((right - left) / 255.0, -1, 1))


@pytest.fixture
def fake_models(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    import workbench.models.driving as driving

    loaded: list[Path] = []

    def load_driver(path: Path, **_: object) -> FakeModelDriver:
        loaded.append(Path(path))
        return FakeModelDriver(path)

    monkeypatch.setattr(driving, "load_driver", load_driver)
    monkeypatch.setattr(
        driving, "driver_sha256", lambda path: hashlib.sha256(Path(path).read_bytes()).hexdigest()
    )
    return loaded


def test_campaign_records_then_resumes(tmp_path: Path, fake_models: list[Path]) -> None:
    (tmp_path / "models").mkdir()
    model = tmp_path / "models" / "fake"
    model.write_bytes(b"weights v1")
    campaign = tmp_path / "campaign.toml"
    campaign.write_text(CAMPAIGN)
    runs = load_campaign(campaign)
    assert [r.name for r in runs] == ["nominal-s0", "nominal-s1", "fake-fog-0.5", "fake-night"]
    assert [r.role for r in runs] == ["nominal", "nominal", "anomalous", "anomalous"]
    assert runs[2].driver_path == model.resolve()  # relative to the campaign file

    out = tmp_path / "logs"
    first = simulate_campaign(runs, out, quiet=True)
    assert [r.status for r in first.runs] == ["recorded"] * 4
    assert len(fake_models) == 1  # the model is loaded once for its two runs
    assert read_frame_table(out / "fake-night.mcap").simulation.driving_model == "fake"
    stamp = (out / "nominal-s0.mcap").stat().st_mtime_ns

    # interrupted campaign: one log missing; another recorded with an older spec
    (out / "nominal-s1.mcap").unlink()
    campaign.write_text(
        CAMPAIGN.replace('condition = ["fog:0.5", "night"]', 'condition = ["fog:0.6", "night"]')
    )
    result = runner.invoke(
        app, ["simulate", "campaign", str(campaign), "--out", str(out), "--quiet"]
    )
    assert result.exit_code == 0, result.output
    assert "2 recorded" in result.output and "2 already there" in result.output
    assert (out / "nominal-s0.mcap").stat().st_mtime_ns == stamp  # skipped, untouched

    # a retrained model (new checkpoint hash) re-records its runs
    model.write_bytes(b"weights v2")
    again = simulate_campaign(load_campaign(campaign), out, quiet=True)
    assert [r.status for r in again.runs] == ["skipped", "skipped", "replaced", "replaced"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[[runs]]\ntrak = "lake"', "unknown key"),
        ('[[runs]]\ndriver = "no/such/model"', "neither 'expert' nor an existing model"),
        ('[[runs]]\nname = "same"\nseed = [1, 2]', "also produced by"),
        ("fps = 20", "at least one"),
        ('[[runs]]\nrole = "weird"', "role must be one of"),
        ('[[runs]]\nspeed = ["fast"]', "speed must be a number"),
    ],
)
def test_campaign_errors_name_the_problem(tmp_path: Path, text: str, message: str) -> None:
    from workbench.errors import ConfigError

    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_campaign(path)


def test_speeds_and_start_points_expand_like_the_other_lists(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(
        '[[runs]]\nname = "r-{condition_name}-{speed}-{start_s}"\n'
        'condition = "night:ramp(0,1)+fog:ramp(0,1)"\nspeed = [6, 10.5]\nstart_s = [0, 180]\n'
    )
    runs = load_campaign(path)
    assert [r.name for r in runs] == [
        "r-night-fog-6-0", "r-night-fog-6-180", "r-night-fog-10.5-0", "r-night-fog-10.5-180",
    ]  # fmt: skip
    assert [(r.episode.speed, r.episode.start_s) for r in runs[:2]] == [(6.0, 0.0), (6.0, 180.0)]


def test_the_documented_example_campaign_parses(tmp_path: Path) -> None:
    import re

    readme = Path(__file__).resolve().parents[2] / "campaigns" / "README.md"
    text = re.search(r"```toml\n(.*?)```", readme.read_text(), re.S).group(1)
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "dave2-s0").write_bytes(b"weights")
    (tmp_path / "campaigns").mkdir()
    path = tmp_path / "campaigns" / "my_campaign.toml"
    path.write_text(text)
    runs = load_campaign(path)
    assert len(runs) == 2 * 3 + 5 * 2
    assert runs[0].name == "train-lake-s0" and runs[0].episode.recovery_every_s == 4
    assert {r.benchmark for r in runs} == {"training", "workbench-v1"}
    assert runs[-1].name == "dave2-s0-lake-night-fog-0.5-s1" and runs[-1].episode.laps == 2


@pytest.mark.ray
@pytest.mark.slow
def test_ray_campaign_records_the_same_bytes_as_local(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    runs = [_run(f"r{seed}", seed=seed, duration_s=0.5, condition="rain:0.4") for seed in (0, 1)]
    local = simulate_campaign(runs, tmp_path / "local", quiet=True)
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    try:
        remote = simulate_campaign(runs, tmp_path / "ray", quiet=True, executor="ray")
    finally:
        ray.shutdown()
    assert [r.status for r in remote.runs] == ["recorded", "recorded"]
    for a, b in zip(local.runs, remote.runs, strict=True):
        assert a.out.read_bytes() == b.out.read_bytes()


def test_campaign_command_and_its_alias_record_the_same_bytes(tmp_path: Path) -> None:
    campaign = tmp_path / "c.toml"
    campaign.write_text(
        'duration_s = 0.5\ntrack = "oval"\n[[runs]]\nname = "c-{condition}"\n'
        'condition = ["nominal", "rain:0.6"]\n'
    )
    new = runner.invoke(
        app, ["simulate", "campaign", str(campaign), "--out", str(tmp_path / "new"), "--quiet"]
    )
    assert new.exit_code == 0, new.output
    assert "2 runs into" in new.output and "2 recorded" in new.output
    # the old spelling `simulate --campaign FILE` is gone: one spelling per command
    alias = runner.invoke(
        app, ["simulate", "--campaign", str(campaign), "--out", str(tmp_path / "alias"), "-q"]
    )
    assert alias.exit_code == 2 and "--campaign" in alias.output
    assert not (tmp_path / "alias").exists()
    again = runner.invoke(
        app, ["simulate", "campaign", str(campaign), "--out", str(tmp_path / "new"), "-q"]
    )
    assert again.exit_code == 0 and "2 already there" in again.output
    # a run without a role takes it from its condition
    assert [r.role for r in load_campaign(campaign)] == ["nominal", "anomalous"]


def test_cli_says_which_options_do_not_go_together(tmp_path: Path) -> None:
    campaign = tmp_path / "c.toml"
    campaign.write_text("[[runs]]\n")
    before = runner.invoke(
        app, ["simulate", "--seed", "3", "campaign", str(campaign), "--out", str(tmp_path)]
    )
    assert before.exit_code == 2 and "drop --seed" in before.output
    wrong = runner.invoke(app, ["simulate", "--track", "oval", "--out", str(tmp_path / "x.txt")])
    assert wrong.exit_code == 2 and "expected a .mcap file" in wrong.output
    remote = runner.invoke(
        app, ["simulate", "--out", str(tmp_path / "x.mcap"), "--executor", "ray"]
    )
    # --executor is an option of `simulate campaign` only
    assert remote.exit_code == 2 and "No such option" in remote.output
    lonely = runner.invoke(
        app, ["simulate", "--out", str(tmp_path / "x.mcap"), "--failsafe", "slow"]
    )
    assert lonely.exit_code == 2 and "go with --monitor" in lonely.output
    assert not (tmp_path / "x.mcap").exists()
    help_ = runner.invoke(app, ["simulate", "--help"])
    assert help_.exit_code == 0 and "campaign" in help_.output


@pytest.mark.parametrize(
    ("given", "role"),
    [
        ({"condition": "nominal"}, "nominal"),
        ({"condition": " Nominal "}, "nominal"),
        ({"condition": ""}, "nominal"),
        ({"condition": "fog:0"}, "anomalous"),  # a fog run, even at intensity 0
        ({"condition": "night", "name": "nominal-night"}, "anomalous"),  # the condition decides
        ({"name": "xai-track1-Normal"}, "nominal"),  # no condition known: the name decides
        ({"name": "xai-track1-fog-10"}, "anomalous"),
    ],
)
def test_default_role_one_rule(given: dict[str, str], role: str) -> None:
    from workbench.io.metadata import default_role

    assert default_role(**given) == role
