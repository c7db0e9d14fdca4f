"""scripts/mcd_diagnostics.py on tiny derived logs written with the real LogWriter: Spearman's
rho of the MC-Dropout variance with |mean prediction| and the AUC of fog frames against nominal
frames, by hand."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.factories import make_jpeg
from workbench.io import LogWriter, SimulationInfo
from workbench.io import channels as ch

ROOT = Path(__file__).resolve().parents[2]
MCD = "mcd_s32"
UNRECORDED = "mcd_s8_r0.1_seed1"  # no scorer record, no mean field


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location(
        "mcd_diagnostics", ROOT / "scripts" / "mcd_diagnostics.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["mcd_diagnostics"] = module
    spec.loader.exec_module(module)
    return module


def _log(path, name, role, mean, variance, condition=None):
    """A derived log: camera, steering, the MC-Dropout channel with mean/variance/std fields
    and its scorer record, the other label's bare score; ``condition``: (name, intensity) per
    frame on /sim/condition (None: no channel)."""
    info = SimulationInfo(name=name, benchmark="b", role=role, origin="test", fps=10.0)
    with LogWriter(path, info) as log:
        for i, (m, v) in enumerate(zip(mean, variance, strict=True)):
            t = i * 100_000_000
            log.camera(t, make_jpeg(i % 3))
            log.scalar(ch.STEERING, t, 0.0)
            if condition is not None:
                log.condition(t, *condition[i])
            log.score(MCD, t, float(v), mean=float(m), variance=float(v), std=float(np.sqrt(v)))
            log.score(UNRECORDED, t, float(v))
            log.score("de5", t, 1.0, mean=float(m), variance=1.0)
        log.metadata(
            f"scorer:{MCD}",
            {
                "label": MCD, "scorer": "mc_dropout",
                "config": {"model": "models/mcd-r0.05-seed0.safetensors", "samples": 32,
                           "rate": None},
                "model_sha256": {}, "source_sha256": "0" * 64, "workbench_version": "test",
            },
        )  # fmt: skip
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scored")
    # nominal: the variance grows with |mean| (rho 1); values 0.1 .. 1.0
    mean = np.array([-0.5, 0.1, -0.2, 0.3, 0.05, -0.4])
    _log(folder / "nominal.mcap", "nominal-lake", "nominal", mean, 0.1 + 2 * np.abs(mean))
    # a fog ramp: nominal for 2 frames, then fog at 0.5 with a variance below every nominal one
    fog = [("nominal", 0.0)] * 2 + [("fog", 0.5)] * 2 + [("fog+rain", 0.8)] * 2
    _log(folder / "ramp.mcap", "ramp-fog-8ms-0m", "anomalous", np.full(6, 0.2),
         np.array([0.9, 0.8, 0.01, 0.02, 0.03, 0.04]), fog)  # fmt: skip
    # snow: no fog frame, and a variance above every nominal one
    snow = [("snow", 1.0)] * 6
    _log(folder / "snow.mcap", "ramp-snow-8ms-0m", "anomalous", np.full(6, 0.2),
         np.full(6, 5.0), snow)  # fmt: skip
    # no /sim/condition: fog by the run's name, every frame
    _log(folder / "fixed.mcap", "fixed-fog-0.5-lake", "anomalous", np.full(3, 0.1),
         np.full(3, 0.05))  # fmt: skip
    return folder


def test_rates_and_seeds_come_from_the_record_the_label_or_the_model(script):
    record = {"config": {"model": "out/v3/models/mcd-r0.05-seed1.safetensors", "rate": None}}
    assert script.rate_and_seed("mcd_s32_seed1", record, None) == ("0.05", 1)
    assert script.rate_and_seed("mcd_s32_r0.2", None, 0.05) == ("0.2", 0)
    assert script.rate_and_seed("mcd_s8_r0.1_seed2", None, None) == ("0.1", 2)
    assert script.rate_and_seed("mcd_s32", {"config": {"rate": 0.3}}, 0.05) == ("0.3", 0)
    assert script.rate_and_seed("mcd_s32", None, 0.05) == ("0.05", 0)
    assert script.rate_and_seed("mcd_s32", None, None) == ("as trained", 0)


def test_diagnostics_by_hand(script, logs):
    frames, records = script.read_runs(script.log_paths([logs]))
    assert script.mcd_labels(frames, records) == [MCD, UNRECORDED]
    rows = {r["label"]: r for r in script.diagnostics(frames, records, bootstrap=50)}
    mcd = rows[MCD]
    assert (mcd["rate"], mcd["seed"]) == ("0.05", 0)
    # nominal frames: variance = 0.1 + 2 |mean|, a monotone function: rho 1 in every draw
    assert mcd["rho_nominal"] == (pytest.approx(1.0), pytest.approx(1.0), pytest.approx(1.0))
    # fog frames: 4 of the ramp (intensity 0.5 and 0.8, fog+rain too) and the 3 of the run
    # named fog; all below every nominal variance (>= 0.2): AUC 0 in every draw that has both
    assert (mcd["n_condition"], mcd["n_nominal"]) == (7, 6)
    assert mcd["auc"] == (0.0, 0.0, 0.0)
    nominal_median = np.median(0.1 + 2 * np.abs([-0.5, 0.1, -0.2, 0.3, 0.05, -0.4]))
    assert mcd["median_ratio"] == pytest.approx(0.04 / nominal_median)
    # the unrecorded label: no mean field, its AUC still computed; rate and seed from the label
    other = rows[UNRECORDED]
    assert not other["has_mean"] and (other["rate"], other["seed"]) == ("0.1", 1)
    assert other["auc"][0] == 0.0
    # another scorer set beside them: no rate; a constant score has no rank correlation
    (de5,) = script.diagnostics(frames, records, ["de5"], bootstrap=0, default_rate=0.05)
    assert de5["rate"] == "-" and de5["has_mean"] and np.isnan(de5["rho_all"][0])
    assert de5["auc"][0] == 0.5  # every frame ties


def test_a_higher_intensity_bar_and_another_condition(script, logs):
    frames, records = script.read_runs(script.log_paths([logs]))
    (row,) = script.diagnostics(frames, records, [MCD], min_intensity=0.6, bootstrap=0)
    assert row["n_condition"] == 2 + 3  # fog+rain at 0.8, and the named run (no intensity)
    (snow,) = script.diagnostics(frames, records, [MCD], condition="snow", bootstrap=0)
    assert snow["n_condition"] == 6 and snow["auc"] == (1.0, None, None)


def test_the_table_and_its_errors(script, logs, capsys, tmp_path):
    assert script.main([str(logs), "--bootstrap", "20"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| label | rate | seed | Spearman")
    assert {line.count("|") for line in lines} == {10}  # nine cells on every line
    assert lines[2].startswith(f"| `{MCD}` | 0.05 | 0 | ")
    assert lines[3].startswith(
        f"| `{UNRECORDED}` | 0.1 | 1 | no mean recorded | no mean recorded | 0.00 [0.00, 0.00] | "
    )
    assert script.main([str(logs), "--labels", "thirdeye"]) == 1
    assert "no /uncertainty/<label> channel for thirdeye" in capsys.readouterr().err
    assert script.main([str(tmp_path / "none")]) == 1
    assert "no such log or folder" in capsys.readouterr().err
