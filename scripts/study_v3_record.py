"""What docs/results/v3/study.json says about the benchmark study v3 (scripts/study_v3.py):
the campaign and both variants (runs, failures, frames and failure-free anomalous runs per set),
the independent driver and the monitors' model hashes (the driver's is not among them), the
seeds per method, the models' training (validation MSE, epochs), the references evaluated, the
fail-safe rows and the wall seconds per stage."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from benchmark_study import scorer_configs, stage_rates  # noqa: E402

SEED_SUFFIX = re.compile(r"_seed\d+$")
# the stages that pass over every frame of both variants once
FRAME_STAGES = ("campaign", "score", "evaluate")


def method_of(label: str) -> str:
    """A scorer label without its seed: ``de5_seed2`` -> ``de5``."""
    return SEED_SUFFIX.sub("", label)


def seed_counts(labels: list[str]) -> dict[str, int]:
    """How many training seeds each scorer configuration has among ``labels`` (``de5`` and
    ``de5_seed1`` count 2 for ``de5``), and ``mcd``: the most seeds of any MC-Dropout
    configuration (the seeds run at S = 8; S = 32 and the rate sweep are on seed 0 only)."""
    counts: dict[str, int] = {}
    for label in labels:
        counts[method_of(label)] = counts.get(method_of(label), 0) + 1
    mcd = [n for method, n in counts.items() if method.startswith("mcd_")]
    if mcd:
        counts["mcd"] = max(mcd)
    return dict(sorted(counts.items()))


def run_sets(logs: list[Path]) -> dict[str, Any]:
    """Runs, failures and frames per set, with the anomalous runs that end without a failure
    (the controls: an alarm there reacts to the condition, not to a coming failure)."""
    from campaign_failures import read_run

    runs = [read_run(log) for log in logs]
    sets: dict[str, dict[str, int]] = {}
    for r in runs:
        counts = sets.setdefault(
            r.set, {"runs": 0, "failures": 0, "frames": 0, "failure_free_anomalous": 0}
        )
        counts["runs"] += 1
        counts["failures"] += r.failures
        counts["frames"] += r.frames
        counts["failure_free_anomalous"] += int(r.role == "anomalous" and r.failures == 0)
    return {
        "runs": len(runs),
        "failures": sum(r.failures for r in runs),
        "frames": sum(r.frames for r in runs),
        "sets": dict(sorted(sets.items())),
    }


def model_card(path: Path) -> dict[str, Any]:
    """Seed, validation MSE and epochs of a trained DAVE-2 (its ``.json`` card)."""
    card = json.loads(Path(path).with_suffix(".json").read_text())
    training = card.get("training", {})
    return {
        "seed": card.get("seed"),
        "dropout_rate": card.get("config", {}).get("dropout_rate"),
        "val_mse": card.get("val_loss"),
        "epochs_run": training.get("epochs_run"),
        "stopped_early": training.get("stopped_early"),
    }


def models_record(study: Any, layout: Any) -> dict[str, Any]:
    """Every trained DAVE-2's card, and whether each MC-Dropout model's validation MSE is
    within 1.5x the members' (the issue's convergence check)."""
    members = [
        model_card(member)
        for k in study.SEEDS
        for member in sorted(layout.ensemble(k).glob("member_*.safetensors"))
    ]
    mcd = {path.stem: model_card(path) for path in sorted(layout.models.glob("mcd-*.safetensors"))}
    worst_member = max((m["val_mse"] for m in members), default=None)
    for card in mcd.values():
        card["within_1.5x_members"] = (
            None if worst_member is None else card["val_mse"] <= 1.5 * worst_member
        )
    return {"members": members, "members_worst_val_mse": worst_member, "mc_dropout": mcd}


def failsafe_rows(study: Any, layout: Any) -> list[dict[str, Any]]:
    """One row per fail-safe arm that ran: its summary (``trigger``, ``anomalous_failure_free``
    and the rest of ``study failsafe --json``)."""
    from workbench.pipeline.report import read_failsafe_summary

    rows = []
    for arm in study.failsafe_arms(study.failsafe_share(layout)):
        path = study.failsafe_json(layout, arm)
        if path.exists():
            rows.append({"arm": arm.name, **read_failsafe_summary(path, complete=False)})
    return rows


def variant_record(study: Any, layout: Any, variant: str) -> dict[str, Any]:
    scored = study.scored_logs(layout, variant)
    scorers = scorer_configs(scored[0]) if scored and scored[0].exists() else {}
    results = layout.results(variant) / "run.json"
    references = json.loads(results.read_text())["references"] if results.exists() else None
    return {
        "driver": "independent DAVE-2" if variant == "independent" else "the DE5 monitor (v2)",
        **run_sets(study.campaign_logs(layout, variant)),
        "scorers": scorers,
        "seeds": seed_counts(list(scorers)),
        "references": references,
    }


def study_record(study: Any, layout: Any, jobs: int) -> dict[str, Any]:
    """The whole record; ``study`` is the scripts/study_v3.py module, ``layout`` its Layout."""
    from workbench.io.atomic import sha256_file

    variants = {v: variant_record(study, layout, v) for v in study.VARIANTS}
    monitor_hashes = sorted(
        {s["model_sha256"] for v in variants.values() for s in v["scorers"].values()}
    )
    driver_sha = sha256_file(layout.driver)
    frames = sum(v["frames"] for v in variants.values())
    stages = stage_rates(layout, frames, FRAME_STAGES)
    return {
        "study": "benchmark study v3 (scripts/study_v3.py)",
        "campaign": {"file": str(study.CAMPAIGN), "sha256": sha256_file(ROOT / study.CAMPAIGN)},
        "independent_driver": {
            "path": str(layout.driver),
            "sha256": driver_sha,
            "among_monitor_models": driver_sha in monitor_hashes,
            **model_card(layout.driver),
        },
        "monitor_model_sha256": monitor_hashes,
        "seeds": variants["independent"]["seeds"],
        "variants": variants,
        "models": models_record(study, layout),
        "failsafe_campaign": {
            "file": str(study.FAILSAFE_CAMPAIGN),
            "sha256": sha256_file(ROOT / study.FAILSAFE_CAMPAIGN),
            "driver": "independent",
            "monitor": "deep_ensemble (de5, seed 0)",
        },
        "failsafe": failsafe_rows(study, layout),
        "jobs": jobs,
        "stages": stages,
    }
