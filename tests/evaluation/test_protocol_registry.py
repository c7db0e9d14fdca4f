"""The registry of protocols, the corrected protocol's old name, and what extending means:
a protocol is one class plus its registration, a metric one entry of METRICS."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from tests.factories import make_simulation, write_log
from workbench.cli.main import app
from workbench.errors import ConfigError
from workbench.evaluation import (
    METRICS,
    EvaluationConfig,
    detection_metrics,
    evaluate_frames,
    get_protocol,
    protocol_names,
    resolve_protocols,
)
from workbench.evaluation import protocols as registry
from workbench.evaluation.protocols import CorrectedProtocol, canonical_protocols, register


def _case() -> pl.DataFrame:
    scores = np.zeros(150)
    scores[40:50] = 100.0  # the first failure's window (TTF 1 s) alarms
    scores[5] = 100.0  # and a window far from any failure: a false alarm on the anomalous run
    return pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300), role="nominal"),
            make_frames("anom", scores=scores, onsets=[50, 100]),
        ]
    )


def test_names_aliases_and_both():
    assert protocol_names() == ("icst2024", "corrected")
    assert resolve_protocols("both") == ("icst2024", "corrected")
    assert resolve_protocols("workbench") == ("corrected",)
    assert EvaluationConfig(protocol="workbench").protocol == "corrected"
    assert get_protocol("workbench") is get_protocol("corrected")
    with pytest.raises(ConfigError, match="protocol must be one of icst2024, corrected, got 'x'"):
        EvaluationConfig(protocol="x")
    with pytest.raises(ConfigError, match="already taken"):
        register(CorrectedProtocol())


def test_the_old_name_evaluates_as_the_new_one():
    old = evaluate_frames(_case(), EvaluationConfig(protocol="workbench", confidences=(0.9,)))
    new = evaluate_frames(_case(), EvaluationConfig(protocol="corrected", confidences=(0.9,)))
    assert set(old.summary["protocol"]) == {"corrected"}
    for name, table in new.tables().items():
        assert old.tables()[name].equals(table), name


def test_old_result_tables_read_with_todays_names():
    table = pl.DataFrame({"protocol": ["workbench", "icst2024"], "x": [1, 2]})
    assert canonical_protocols(table)["protocol"].to_list() == ["corrected", "icst2024"]
    assert canonical_protocols(table.drop("protocol")).columns == ["x"]


def test_cli_help_names_every_protocol():
    from workbench.cli.evaluate import DEFAULT_PROTOCOL, PROTOCOL_HELP

    assert DEFAULT_PROTOCOL == registry.DEFAULT_PROTOCOL
    for name in protocol_names():
        assert name in PROTOCOL_HELP
    for protocol in map(get_protocol, protocol_names()):
        assert all(alias in PROTOCOL_HELP for alias in protocol.aliases)


def test_cli_accepts_the_old_name_and_writes_the_new_one(tmp_path):
    rng = np.random.default_rng(1)
    logs = []
    for name, role, onsets in (("nom", "nominal", []), ("anom", "anomalous", [70])):
        sim = make_simulation(
            name=name,
            role=role,
            n_frames=100,
            fps=10,
            onsets=onsets,
            scores={"a": rng.gamma(4, 0.25, 100)},
            image_shape=(4, 4),
        )
        logs.append(write_log(tmp_path / f"{name}.mcap", sim))
    out = tmp_path / "r"
    args = ["evaluate", *map(str, logs), "--out", str(out), "--confidence", "0.9", "-q"]
    result = CliRunner().invoke(app, [*args, "--protocol", "workbench"])
    assert result.exit_code == 0, result.output
    assert set(pl.read_parquet(out / "summary.parquet")["protocol"]) == {"corrected"}
    bad = CliRunner().invoke(app, [*args, "--protocol", "nope"])
    assert bad.exit_code == 2 and "icst2024, corrected, both" in bad.output


class _NominalAlarmsOnly(CorrectedProtocol):
    """A third protocol for the test: the corrected one without anomalous false alarms."""

    name = "corrected_nominal_fp"
    aliases = ()
    description = "corrected, nominal false alarms only"

    def false_alarms(self, counts: pl.DataFrame) -> pl.DataFrame:
        return counts.with_columns(
            pl.col("fp_nominal").alias("fp"), pl.col("tn_nominal").alias("tn")
        )


@pytest.fixture
def third_protocol(monkeypatch):
    # register into copies, so that the registry is as before after the test
    monkeypatch.setattr(registry, "_PROTOCOLS", dict(registry._PROTOCOLS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    return register(_NominalAlarmsOnly())


def test_a_third_protocol_is_one_class_and_its_registration(third_protocol):
    assert resolve_protocols("both") == ("icst2024", "corrected", "corrected_nominal_fp")
    config = dict(confidences=(0.9,), ttfs=(1,))
    third = evaluate_frames(_case(), EvaluationConfig(protocol=third_protocol.name, **config))
    corrected = evaluate_frames(_case(), EvaluationConfig(**config))
    row = pl.col("level") == "simulation"
    mine = third.summary.filter(row).row(0, named=True)
    theirs = corrected.summary.filter(row).row(0, named=True)
    assert mine["protocol"] == "corrected_nominal_fp"
    assert mine["fp"] == mine["fp_nominal"] < theirs["fp"]
    assert (mine["tp"], mine["fn"]) == (theirs["tp"], theirs["fn"])
    assert third.thresholds["threshold"].equals(corrected.thresholds["threshold"])


def test_a_metric_is_one_entry_of_metrics(monkeypatch):
    monkeypatch.setitem(METRICS, "f1", lambda c: (c.tp, c.tp + 0.5 * c.fp + 0.5 * c.fn))
    assert detection_metrics(tp=2, fn=1, fp=1, tn=5)["f1"] == pytest.approx(2 / 3)
    summary = evaluate_frames(_case(), EvaluationConfig(confidences=(0.9,), ttfs=(1,))).summary
    # the metric follows the others, and its interval (null: no bootstrap asked for) theirs
    assert summary.columns[summary.columns.index("fpr") + 1] == "f1"
    assert summary.columns[-2:] == ["f1_ci_low", "f1_ci_high"]
    assert summary["f1"].null_count() == 0
    per_sim = summary.filter((pl.col("level") == "simulation") & pl.col("ttf").is_not_null())
    tp, fn, fp = (per_sim[c][0] for c in ("tp", "fn", "fp"))
    assert per_sim["f1"][0] == pytest.approx(tp / (tp + 0.5 * fp + 0.5 * fn) if tp else 0.0)


def test_both_is_no_protocol_name_nor_alias(third_protocol):
    class Both(_NominalAlarmsOnly):
        name = "both"

    class AliasBoth(_NominalAlarmsOnly):
        name = "another"
        aliases = ("both",)

    for protocol in (Both(), AliasBoth()):
        with pytest.raises(ConfigError, match="protocol name 'both' is already taken"):
            register(protocol)
    assert "another" not in protocol_names()


def test_protocols_in_registration_order_unknown_ones_after():
    assert registry.ordered(["zz", "corrected", "aa", "icst2024"]) == [
        "icst2024",
        "corrected",
        "aa",
        "zz",
    ]
    assert registry.ordered({"corrected"}) == ["corrected"]
    table = pl.DataFrame({"protocol": ["zz", "corrected", "aa", "icst2024"], "x": [1, 2, 3, 4]})
    assert table.sort(registry.by_protocol("x"))["protocol"].to_list() == [
        "icst2024",
        "corrected",
        "aa",
        "zz",
    ]
