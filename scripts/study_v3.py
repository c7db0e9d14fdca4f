"""The benchmark study v3: campaign v3 recorded twice, driven by a DAVE-2 that no monitor contains
(``independent``, the black-box setting) and by the DE5 ensemble that is also its monitor
(``self``, the paper's online setting and study v2's), with three training seeds per method.

    .venv/bin/python scripts/study_v3.py                 # from the repository root; resumes
    .venv/bin/python scripts/study_v3.py --only models   # one stage (--list prints them)

Every stage resumes: a model, log or table already on disk is kept, so an interrupted study is
started again with the same command. Work goes to OUT (default ``out/v3``):

- ``training/``: the expert's training data (``campaigns/training.toml``);
- ``models/``: the independent driver (one DAVE-2, seed 200, the members' recipe), the members
  of seeds 5-14 (ensembles ``de5-seed1`` = seeds 5-9 and ``de5-seed2`` = 10-14; ``de5-seed0``
  is the shipped ``sample_logs/models/dave2-de5``, seeds 0-4, trained by the same recipe on the
  same data), MC-Dropout DAVE-2s at the paper's rate 0.05 (seeds 100-102, 50 epochs at most,
  patience 5) and at 0.1 and 0.2 (seed 100), the SelfOracle VAEs, the single-pass predictors'
  fits on member 0 of each ensemble;
- ``<variant>/campaign``, ``scored``, ``results``, ``failsafe``: per variant.

Scorer labels: seed 0 keeps the default label (``de5``, ``mcd_s32``, ``selforacle``, ...), the
other seeds add ``_seed<K>``; the rate sweep adds ``_r<rate>``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from benchmark_study import (  # noqa: E402
    _environment,
    record_stage,  # OUT/stages.json: the wall seconds of each stage, summed over invocations
    write_text,
)
from study_commands import Job, run, run_jobs  # noqa: E402
from study_v3_failsafe import (  # noqa: E402, F401 (the record and the tests read these here)
    FAILSAFE_BENCHMARK,
    FAILSAFE_CAMPAIGN,
    failsafe_arms,
    failsafe_json,
    failsafe_share,
    stage_failsafe,
)

CAMPAIGN = Path("campaigns/benchmark-v3.toml")
TRAINING_CAMPAIGN = Path("campaigns/training.toml")
SHIPPED_DE5 = Path("sample_logs/models/dave2-de5")
# the shipped models' recipe (scripts/make_sample_logs.sh): every 2nd frame, at most 10 epochs
MEMBER_RECIPE = ("--every", "2", "--epochs", "10", "--patience", "3", "--threads", "1")
# MC-Dropout to convergence (issue 35: the v2 model stopped at the 10-epoch cap while improving)
MCD_RECIPE = ("--every", "2", "--epochs", "50", "--patience", "5", "--threads", "1")
DRIVER_SEED = 200
SEEDS = (0, 1, 2)
MCD_SEED = 100  # the shipped MC-Dropout model's seed; seeds 100, 101, 102
MCD_RATE = 0.05  # the rate of the paper's published traces
MCD_SWEEP_RATES = (0.1, 0.2)
SELFORACLE_TRAINING = ("--epochs", "5", "--every", "2")
VARIANTS = ("independent", "self")
# where the campaign and the scoring run (main's --executor/--address): local processes, or Ray
EXECUTION = {"executor": "local", "address": None}


def executor_options(local: str, jobs: int | None = None) -> list[str]:
    """``--executor`` (and ``--address``, or ``--jobs`` for local processes) for a campaign or
    score command: ``local`` is the command's own choice for this machine, Ray when the study
    was asked for it."""
    if EXECUTION["executor"] != "ray":
        return ["--executor", local, *(["--jobs", str(jobs)] if jobs else [])]
    address = ["--address", str(EXECUTION["address"])] if EXECUTION["address"] else []
    return ["--executor", "ray", *address]


def member_seeds(seed: int) -> range:
    """The member seeds of ensemble ``seed`` (0: 0-4, 1: 5-9, 2: 10-14)."""
    return range(5 * seed, 5 * seed + 5)


def suffix(seed: int) -> str:
    return "" if seed == 0 else f"_seed{seed}"


@dataclass(frozen=True)
class Layout:
    """Where the study's files are."""

    out: Path
    docs: Path

    @property
    def training(self) -> Path:
        return self.out / "training"

    @property
    def models(self) -> Path:
        return self.out / "models"

    @property
    def driver(self) -> Path:
        return self.models / "driver.safetensors"

    def member(self, seed: int) -> Path:
        return self.models / "members" / f"member-seed{seed}.safetensors"

    def ensemble(self, seed: int) -> Path:
        return SHIPPED_DE5 if seed == 0 else self.models / f"de5-seed{seed}"

    def mcd(self, seed: int, rate: float = MCD_RATE) -> Path:
        return self.models / f"mcd-r{rate:g}-seed{seed}.safetensors"

    def selforacle(self, variant: str, seed: int) -> Path:
        return self.models / variant / f"selforacle-seed{seed}.safetensors"

    def fit(self, kind: str, seed: int) -> Path:
        return self.models / f"{kind}-seed{seed}.safetensors"

    def variant(self, name: str) -> Path:
        return self.out / name

    def campaign(self, variant: str) -> Path:
        return self.variant(variant) / "campaign"

    def scored(self, variant: str) -> Path:
        return self.variant(variant) / "scored"

    def results(self, variant: str) -> Path:
        return self.variant(variant) / "results"

    @property
    def stages(self) -> Path:
        return self.out / "stages.json"


def each_variant(work: Callable[[str], None], jobs: int) -> None:
    """``work(variant)`` for both variants, side by side when there are two jobs."""
    with ThreadPoolExecutor(max_workers=max(1, min(jobs, len(VARIANTS)))) as pool:
        list(pool.map(work, VARIANTS))


# ---------------------------------------------------------------------------------------------
# stages: data and models


def stage_training(layout: Layout, jobs: int) -> None:
    run(["simulate", "campaign", TRAINING_CAMPAIGN, "--out", layout.training, "--quiet"])


def training_logs(layout: Layout) -> list[Path]:
    logs = sorted(layout.training.glob("train-*.mcap"))
    if not logs:
        sys.exit(f"study v3: no training logs in {layout.training}; run the training stage")
    return logs


def model_jobs(layout: Layout) -> list[Job]:
    """The DAVE-2 trainings, the longest first (MC-Dropout runs up to 50 epochs, a member 10)."""
    train = ["train", "dave2", *training_logs(layout)]
    mcd = [
        Job(layout.mcd(k), (*train, "--out", layout.mcd(k), "--dropout", f"{MCD_RATE:g}",
                            "--seed", str(MCD_SEED + k), *MCD_RECIPE, "--quiet"))
        for k in SEEDS
    ] + [
        Job(layout.mcd(0, rate), (*train, "--out", layout.mcd(0, rate), "--dropout", f"{rate:g}",
                                  "--seed", str(MCD_SEED), *MCD_RECIPE, "--quiet"))
        for rate in MCD_SWEEP_RATES
    ]  # fmt: skip
    members = [
        Job(layout.member(s), (*train, "--out", layout.member(s), "--seed", str(s),
                               *MEMBER_RECIPE, "--quiet"))
        for k in SEEDS[1:]
        for s in member_seeds(k)
    ]  # fmt: skip
    driver = Job(
        layout.driver,
        (*train, "--out", layout.driver, "--seed", str(DRIVER_SEED), *MEMBER_RECIPE, "--quiet"),
    )
    return [*mcd, driver, *members]


def assemble_ensemble(layout: Layout, seed: int) -> None:
    """``de5-seed<K>/member_0i.safetensors`` (and cards): hard links to the members trained
    one by one (each is its own resumable job), in seed order, and ``ensemble.json``."""
    folder = layout.ensemble(seed)
    if (folder / "ensemble.json").exists():
        return
    staging = folder.with_name(folder.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    cards = []
    for index, member_seed in enumerate(member_seeds(seed)):
        source = layout.member(member_seed)
        for ext in (".safetensors", ".json"):
            os.link(source.with_suffix(ext), staging / f"member_{index:02d}{ext}")
        cards.append(json.loads(source.with_suffix(".json").read_text()))
    summary = {  # the fields of the ensemble.json that `workbench train dave2 --members` writes
        "architecture": cards[0]["architecture"],
        "config": cards[0]["config"],
        "members": [f"member_{i:02d}.safetensors" for i in range(len(cards))],
        "mutant": None,
        "seeds": [card["seed"] for card in cards],
        "val_losses": [card["val_loss"] for card in cards],
        "trained_by": "scripts/study_v3.py, models stage: one `train dave2` per member",
    }
    write_text(staging / "ensemble.json", json.dumps(summary, indent=1) + "\n")
    shutil.rmtree(folder, ignore_errors=True)
    staging.rename(folder)


def stage_models(layout: Layout, jobs: int) -> None:
    run_jobs(model_jobs(layout), jobs, layout.models / "training.log")
    for seed in SEEDS[1:]:
        assemble_ensemble(layout, seed)


# ---------------------------------------------------------------------------------------------
# stages: the campaign in both variants, the models fitted on it


def campaign_command(layout: Layout, variant: str) -> list[str | Path]:
    driver = ["--driver", layout.driver] if variant == "independent" else []
    return ["simulate", "campaign", CAMPAIGN, *driver, "--out", layout.campaign(variant),
            *executor_options("local"), "--quiet"]  # fmt: skip


def stage_campaign(layout: Layout, jobs: int) -> None:
    """Both variants side by side (each ``simulate campaign`` records its runs one by one)."""
    if not layout.driver.exists():
        sys.exit(f"study v3: {layout.driver} is missing; run the models stage")

    def record(variant: str) -> None:
        run(campaign_command(layout, variant), layout.variant(variant) / "campaign.log")

    each_variant(record, jobs)


def campaign_logs(layout: Layout, variant: str) -> list[Path]:
    return sorted(layout.campaign(variant).glob("*.mcap"))


def nominal_logs(layout: Layout, variant: str) -> list[Path]:
    return [log for log in campaign_logs(layout, variant) if log.name.startswith("nominal-")]


def selforacle_seeds(variant: str) -> tuple[int, ...]:
    """Three VAEs where the monitors are independent of the driver; the self-monitoring variant
    repeats study v2's setting with one."""
    return SEEDS if variant == "independent" else (0,)


def fit_jobs(layout: Layout) -> list[Job]:
    """The SelfOracle VAEs (on each variant's nominal campaign runs, as in study v2) and the
    single-pass predictors' fits on member 0 of each ensemble. Those are fitted on the
    driving model's training data (every 2nd frame, as it was trained): the reference of a
    last-layer Laplace approximation and of a feature-space distance is the training set, and
    the campaign's nominal runs stay for the thresholds alone."""
    vaes = [
        Job(layout.selforacle(v, k), ("train", "selforacle", *nominal_logs(layout, v), "--out",
                                      layout.selforacle(v, k), "--seed", str(k),
                                      *SELFORACLE_TRAINING, "--threads", "1", "--quiet"))
        for v in VARIANTS
        for k in selforacle_seeds(v)
    ]  # fmt: skip
    training = training_logs(layout)
    fits = [
        Job(layout.fit(kind, k), ("train", kind, *training, "--model",
                                  layout.ensemble(k) / "member_00.safetensors", "--every", "2",
                                  "--out", layout.fit(kind, k), "--quiet"))
        for k in SEEDS
        for kind in ("laplace", "feature-knn")
    ]  # fmt: skip
    return [*vaes, *fits]


def stage_fits(layout: Layout, jobs: int) -> None:
    run_jobs(fit_jobs(layout), jobs, layout.models / "fits.log")


# ---------------------------------------------------------------------------------------------
# stages: scoring


def seed_scorers(layout: Layout, variant: str, k: int) -> list[str]:
    """What runs on every seed: DE5, MC-Dropout at S = 8 (S = 32 for seed 0 only: the S sweep of
    seed 0 says how much S changes), SelfOracle and the single-pass predictors."""
    tag = suffix(k)
    ensemble, member0 = layout.ensemble(k), layout.ensemble(k) / "member_00.safetensors"
    knn = layout.fit("feature-knn", k)
    return [
        f"deep_ensemble:model={ensemble},label=de5{tag}",
        f"mc_dropout:model={layout.mcd(k)},samples=8,label=mcd_s8{tag}",
        f"selforacle:model={layout.selforacle(variant, k)},label=selforacle{tag}",
        f"laplace:model={layout.fit('laplace', k)},label=laplace{tag}",
        f"feature_knn:model={knn},label=feature_knn{tag}",
        f"feature_mahalanobis:model={knn},label=feature_mahalanobis{tag}",
        f"metamorphic:model={member0},label=metamorphic{tag}",
    ]


def scorers(layout: Layout, variant: str) -> list[str]:
    """The paper's settings on seed 0 (DE5, MC-Dropout S = 32, SelfOracle, ThirdEye n = 20),
    every seed's scorers (:func:`seed_scorers`) where the monitors are independent, and the
    sweeps of RQ2 (DE2, DE3 per seed; MC-Dropout S = 16 and the rates 0.1, 0.2 at S = 8)."""
    main = [
        f"mc_dropout:model={layout.mcd(0)},samples=32,label=mcd_s32",
        "thirdeye:smooth_samples=20",
    ]
    if variant == "self":  # study v2's setting: the four methods, one model each
        return [
            f"deep_ensemble:model={layout.ensemble(0)},label=de5",
            *main,
            f"selforacle:model={layout.selforacle(variant, 0)},label=selforacle",
        ]
    sweep = [
        f"deep_ensemble:model={layout.ensemble(k)},members={n},label=de{n}{suffix(k)}"
        for k in SEEDS
        for n in (2, 3)
    ] + [f"mc_dropout:model={layout.mcd(0)},samples=16,label=mcd_s16"] + [
        f"mc_dropout:model={layout.mcd(0, rate)},samples=8,label=mcd_s8_r{rate:g}"
        for rate in MCD_SWEEP_RATES
    ]  # fmt: skip
    return [*main, *(s for k in SEEDS for s in seed_scorers(layout, variant, k)), *sweep]


def stage_score(layout: Layout, jobs: int) -> None:
    """Each variant's logs through its scorers: one ``workbench score`` per variant, its logs
    spread over JOBS one-thread worker processes, longest first, each log decoded once for all
    scorers and written when they are done (a rerun skips the scorers a derived log holds)."""
    for variant in VARIANTS:
        options = [arg for spec in scorers(layout, variant) for arg in ("--scorer", spec)]
        run(["score", *campaign_logs(layout, variant), *options, "--out", layout.scored(variant),
             *executor_options("processes", jobs), "--quiet"],
            layout.variant(variant) / "score.log")  # fmt: skip


def scored_logs(layout: Layout, variant: str) -> list[Path]:
    return [layout.scored(variant) / log.name for log in campaign_logs(layout, variant)]


# ---------------------------------------------------------------------------------------------
# stages: evaluation, cost, the paper's rows, the report


def stage_evaluate(layout: Layout, jobs: int) -> None:
    """Every scorer of each variant, both protocols (references, intervals and paired tests
    come with every ``workbench evaluate``); the variants side by side."""

    def evaluate(variant: str) -> None:
        if (layout.results(variant) / "run.json").exists():
            print(f"= {layout.results(variant)} exists")
            return
        command = ["evaluate", *scored_logs(layout, variant), "--protocol", "both", "--out",
                   layout.results(variant), "--quiet"]  # fmt: skip
        run(command, layout.variant(variant) / "evaluate.log")

    each_variant(evaluate, jobs)


# RQ4: the study's scorers at their bench cases (DE10 too: ensemble size costs linearly)
COST_CASES = ("de5", "de10", "mcd_s32", "mcd_s8", "selforacle", "thirdeye", "laplace",
              "feature_knn", "metamorphic")  # fmt: skip


def stage_cost(layout: Layout, jobs: int) -> None:
    from workbench.scoring.registry import registered_bench_cases

    known = {case.name for case in registered_bench_cases(quick=False)}
    cases = [a for case in COST_CASES if case in known for a in ("--case", case)]
    out = layout.out / "cost"
    run(["bench", "scorers", *cases, "--threads", "1", "--out", out, "--quiet"])
    for variant in VARIANTS:  # where the report of each variant finds it
        shutil.copy2(out / "bench_scorers.parquet", layout.results(variant))


def stage_paper(layout: Layout, jobs: int) -> None:
    """The paper's own models on its published traces, beside the study (when present)."""
    from benchmark_study import PAPER_TRACES

    if not (PAPER_TRACES / "results").is_dir():
        print(f"= {PAPER_TRACES} absent: the paper's rows are left out")
        return
    run(["replicate", "icst2024", PAPER_TRACES, "--out", layout.out / "paper", "--no-report",
         "--quiet"])  # fmt: skip


def stage_report(layout: Layout, jobs: int) -> None:
    """One report per variant into DOCS/<variant>, with its per-set tables."""
    for variant in VARIANTS:
        docs = layout.docs / variant
        run(["report", layout.results(variant), "--out", docs, "--quiet"])
        tables = subprocess.run(
            [sys.executable, str(ROOT / "scripts" / "study_tables.py"),
             str(layout.results(variant))],
            check=True, capture_output=True, text=True,
        ).stdout  # fmt: skip
        write_text(docs / "tables.md", tables)


def script_output(script: str, *args: str | Path) -> str:
    """The standard output of one of scripts/ (exit when it fails)."""
    command = [sys.executable, str(ROOT / "scripts" / script), *map(str, args)]
    done = subprocess.run(command, capture_output=True, text=True, env=_environment(), check=False)
    if done.returncode:
        sys.exit(f"study v3: scripts/{script} exited {done.returncode}: {done.stderr[-2000:]}")
    return done.stdout


def stage_analysis(layout: Layout, jobs: int) -> None:
    """DOCS/answer.md (the report's answer of both variants side by side, with the claims
    verdict), DOCS/seed_spread.md (every method over its seeds, independent driver) and
    DOCS/mcd_diagnostics.md (MC-Dropout's variance against its |prediction|, fog against
    nominal, per rate and seed: docs/scoring.md quotes it)."""
    from workbench.scoring.registry import parse_scorer_spec

    results = [layout.results(v) for v in VARIANTS]
    names = ("independent driver", "self-monitoring")
    answer = script_output("answer_side_by_side.py", *results, "--names", *names)
    write_text(layout.docs / "answer.md", answer)
    spread = script_output("seed_spread.py", layout.results("independent"), "--confidence", "0.999")
    write_text(layout.docs / "seed_spread.md", spread)
    specs = map(parse_scorer_spec, scorers(layout, "independent"))
    labels = [spec.label for spec in specs if spec.name == "mc_dropout"] + ["de5"]
    logs = scored_logs(layout, "independent")
    diagnostics = script_output("mcd_diagnostics.py", *logs, "--labels", *labels)
    write_text(layout.docs / "mcd_diagnostics.md", diagnostics)


def stage_study(layout: Layout, jobs: int) -> None:
    """DOCS/study.json (scripts/study_v3_record.py)."""
    from study_v3_record import study_record

    record = study_record(sys.modules[__name__], layout, jobs)
    path = layout.docs / "study.json"
    write_text(path, json.dumps(record, indent=2) + "\n")
    print(f"wrote {path}")


# ---------------------------------------------------------------------------------------------
# stage bookkeeping


STAGES: dict[str, Callable[[Layout, int], None]] = {
    "training": stage_training,
    "models": stage_models,
    "campaign": stage_campaign,
    "fits": stage_fits,
    "score": stage_score,
    "evaluate": stage_evaluate,
    "failsafe": stage_failsafe,
    "cost": stage_cost,
    "paper": stage_paper,
    "report": stage_report,
    "analysis": stage_analysis,
    "study": stage_study,
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/v3"), help="work folder")
    parser.add_argument("--docs", type=Path, default=Path("docs/results/v3"))
    parser.add_argument("--jobs", type=int, default=2, help="parallel processes")
    parser.add_argument("--only", choices=list(STAGES), action="append", help="these stages")
    parser.add_argument("--list", action="store_true", help="print the stages and exit")
    parser.add_argument("--executor", choices=("local", "ray"), default="local",
                        help="ray: the campaign and the scoring run as Ray tasks")  # fmt: skip
    parser.add_argument("--address", help="with --executor ray: the cluster (default: local Ray)")
    args = parser.parse_args(argv)
    EXECUTION.update(executor=args.executor, address=args.address)
    if args.list:
        print("\n".join(STAGES))
        return 0
    os.chdir(ROOT)
    layout = Layout(args.out, args.docs)
    started = time.perf_counter()
    for stage in args.only or list(STAGES):
        print(f"[{time.perf_counter() - started:7.0f} s] {stage} ({time.strftime('%H:%M')})",
              flush=True)  # fmt: skip
        t0 = time.perf_counter()
        STAGES[stage](layout, args.jobs)
        record_stage(layout, stage, time.perf_counter() - t0)
    print(f"[{time.perf_counter() - started:7.0f} s] done")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
