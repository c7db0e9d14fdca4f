"""The episode reports to a recorder (it writes no file itself): what it reports, in which
order, the onset rule of its failures, and the MCAP recorder against an in-memory one."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from workbench.io import LogReader, LogWriter, SimulationInfo, channels, read_frame_table
from workbench.io.episode_log import McapRecorder
from workbench.sim.drivers import ConstantDriver, ExpertDriver
from workbench.sim.episode import EpisodeRecorder, EpisodeResult, EpisodeSpec, run_episode
from workbench.sim.observation import Observation
from workbench.sim.track import make_track


@dataclass
class MemoryRecorder:
    """Keeps what the episode reports, in order."""

    frames: list[tuple[int, float, float, bool]] = field(default_factory=list)
    conditions: list[tuple[int, str, float]] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    result: EpisodeResult | None = None

    def frame(self, obs: Observation, steering: float, throttle: float) -> None:
        self.frames.append((obs.frame, steering, throttle, obs.off_track))
        self.events.append("frame")

    def condition(self, t_ns: int, name: str, intensity: float) -> None:
        self.conditions.append((t_ns, name, intensity))
        self.events.append("condition")

    def finish(self, result: EpisodeResult) -> None:
        self.result = result
        self.events.append("finish")


SPEC = EpisodeSpec(track="oval", duration_s=1.0, condition="fog:0.4")


def _expert() -> ExpertDriver:
    return ExpertDriver(make_track("oval"), noise=0.0)


def test_memory_recorder_gets_every_frame_the_condition_once_and_the_result() -> None:
    recorder = MemoryRecorder()
    assert isinstance(recorder, EpisodeRecorder)
    result = run_episode(SPEC, _expert(), recorder=recorder, render=False)
    assert [f[0] for f in recorder.frames] == list(range(20)) == list(range(result.frames))
    assert recorder.conditions == [(0, "fog", 0.4)]  # a fixed condition: at the first frame only
    assert recorder.events[:2] == ["frame", "condition"] and recorder.events[-1] == "finish"
    assert recorder.result == result
    assert all(-1.0 <= s <= 1.0 and -1.0 <= t <= 1.0 for _, s, t, _ in recorder.frames)


def test_ramped_condition_is_reported_every_frame_with_its_intensity() -> None:
    recorder = MemoryRecorder()
    run_episode(
        replace(SPEC, condition="fog:ramp(0,1)"), _expert(), recorder=recorder, render=False
    )
    intensities = [i for _, _, i in recorder.conditions]
    assert len(intensities) == 20 and intensities[0] == 0.0 and intensities[-1] == 1.0
    assert [t for t, _, _ in recorder.conditions] == [round(k * 1e9 / 20) for k in range(20)]


def test_the_mcap_recorder_writes_what_the_memory_recorder_is_told(tmp_path: Path) -> None:
    memory = MemoryRecorder()
    run_episode(SPEC, _expert(), recorder=memory)
    info = SimulationInfo(name="r", benchmark="b", role="anomalous", origin="workbench-sim")
    with LogWriter(tmp_path / "r.mcap", info) as log:
        result = run_episode(SPEC, _expert(), recorder=McapRecorder(log, SPEC.jpeg_quality))
    table = read_frame_table(tmp_path / "r.mcap").df
    assert table["steering"].to_list() == [s for _, s, _, _ in memory.frames]
    assert table["throttle"].to_list() == [max(0.0, t) for _, _, t, _ in memory.frames]
    assert table["brake"].to_list() == [max(0.0, -t) for _, _, t, _ in memory.frames]
    with LogReader(tmp_path / "r.mcap") as reader:
        assert reader.topics()[channels.CAMERA].message_count == result.frames == 20
        assert [m for _, m in reader.iter_json(channels.CONDITION)] == [
            {"name": "fog", "intensity": 0.4}
        ]
        assert reader.metadata()[channels.EPISODE_METADATA]["frames"] == "20"


class OffAtStart:
    """A simulator whose car starts off the road, is put back at frame 3 and leaves it again at
    frame 6: one failure onset (frame 6), not two."""

    fps = 20.0

    def reset(self, seed: int) -> Observation:
        self.frame = 0
        return self._observe()

    def step(self, steering: float, throttle: float) -> Observation:
        self.frame += 1
        return self._observe()

    def _observe(self) -> Observation:
        off = self.frame < 3 or 6 <= self.frame < 9
        return Observation(
            frame=self.frame, t_ns=int(self.frame * 5e7), image=None, x=0.0, y=0.0, yaw=0.0,
            speed=8.0, steering=0.0, throttle=0.0, cte=3.0 if off else 0.0, heading_error=0.0,
            off_track=off, progress=self.frame / 100, track_s=0.0,
        )  # fmt: skip


def test_a_run_that_starts_off_track_has_no_failure_at_its_first_frame() -> None:
    spec = EpisodeSpec(track="oval", duration_s=0.6)  # 12 frames
    recorder = MemoryRecorder()
    result = run_episode(spec, ConstantDriver(0.0), simulator=OffAtStart(), recorder=recorder)
    assert [f[3] for f in recorder.frames][:7] == [True, True, True, False, False, False, True]
    assert result.failures == 1 and result.failure_frames == (6,)
    assert result.max_abs_cte == 3.0 and np.isclose(result.mean_abs_cte, 3.0 * 6 / 12)
