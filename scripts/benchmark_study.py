"""The benchmark study v2: campaign v2 at the paper's settings through score, evaluate (both
protocols), the fail-safe study and the report, written into ``docs/results/`` with
``docs/results/study.json``. Every stage resumes, so an interrupted study is started again with
the same command.

    .venv/bin/python scripts/benchmark_study.py                  # from the repository root
    .venv/bin/python scripts/benchmark_study.py --jobs 2 --out out --docs docs/results

Stages (``--only STAGE`` runs one; ``--list`` prints them):

1. ``campaign``: records ``campaigns/benchmark.toml`` into OUT/benchmark (84 runs; runs already
   recorded with the same spec are kept);
2. ``selforacle``: trains the SelfOracle VAE on the campaign's 14 nominal runs (every 2nd frame,
   5 epochs; kept when the checkpoint exists);
3. ``score``: every run with DE5, MC-Dropout S = 32, SelfOracle and ThirdEye n = 20 (``avg`` and
   ``avg_grad``), in JOBS ``workbench score`` processes of one torch thread, each log written as
   soon as its scorers are done (a rerun skips the scorers a derived log already holds);
4. ``sweep``: the ensemble-size and sample-count sweep of RQ2 (DE2, DE3; MC-Dropout S = 8, 16)
   into the same derived logs;
5. ``calibrate``: DE5's thresholds (corrected protocol) on the campaign's nominal runs, for the
   fail-safe monitor;
6. ``failsafe``: ``workbench study failsafe`` on ``campaigns/failsafe.toml`` (runs of the
   benchmark campaign and held-out nominal runs) for each arm of :data:`FAILSAFE_ARMS`, the
   runs split over JOBS processes, one baseline arm shared;
7. ``evaluate``: every scorer, both protocols, every confidence level and TTF;
8. ``cost``: ``workbench bench scorers`` for the study's scorers (RQ4; ms per frame at batch 1
   and 64, memory) into the results folder, where the report finds it;
9. ``paper``: ``workbench replicate icst2024`` on the paper's published traces (when
   ``../shared/icst2024`` is there), for the paper's rows beside the study's;
10. ``report``: ``workbench report`` into DOCS with the per-intensity view and the fail-safe
   table, and DOCS/tables.md (per set and condition; ``scripts/study_tables.py``);
11. ``figures``: DOCS/figures.txt, every figure DOCS/README.md quotes, from the tables
    (``scripts/quoted_figures.py``), and the quoted ones the tables no longer give;
12. ``study``: DOCS/study.json (:func:`study_record`).

Wall seconds of each stage are summed over the invocations that ran it (OUT/study/stages.json),
so a resumed study reports what it cost in all; study.json adds the frames per second of the
stages that pass over every campaign frame (each ``workbench score`` also prints its frames per
second per stage: read, decode, each scorer, write).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

CAMPAIGN = Path("campaigns/benchmark.toml")
FAILSAFE_CAMPAIGN = Path("campaigns/failsafe.toml")
SELFORACLE_TRAINING = ("--epochs", "5", "--every", "2")
FAILSAFE_MONITOR = "deep_ensemble"
FAILSAFE_SCORER = "de5"


def main_scorers(selforacle_model: Path) -> list[str]:
    """The paper's settings: DE5, MC-Dropout S = 32, SelfOracle, ThirdEye n = 20."""
    return [
        "deep_ensemble",
        "mc_dropout:samples=32",
        f"selforacle:model={selforacle_model}",
        "thirdeye:smooth_samples=20",
    ]


# RQ2: smaller ensembles and fewer MC-Dropout samples (DE10 needs five more trained members)
SWEEP_SCORERS = (
    "deep_ensemble:members=2",
    "deep_ensemble:members=3",
    "mc_dropout:samples=8",
    "mc_dropout:samples=16",
)


@dataclass(frozen=True)
class FailSafeArm:
    """One fail-safe study: mode, fallback (handover only), calibration method, confidence."""

    mode: str
    fallback: str | None
    method: str
    confidence: float

    @property
    def name(self) -> str:
        fallback = f"-{self.fallback}" if self.fallback else ""
        return f"{self.mode}{fallback}-{self.method}-{self.confidence:g}"

    def options(self) -> list[str]:
        extra = ["--fallback", self.fallback] if self.fallback else []
        return [
            "--failsafe",
            self.mode,
            *extra,
            "--calibration-method",
            self.method,
            "--confidence",
            f"{self.confidence:g}",
        ]


# Gamma at the paper's 0.999; conformal at 0.99, the highest level the campaign's nominal
# windows define (its rank needs at least 1 / (1 - confidence) calibration windows)
_MODES = (("handover", "expert"), ("handover", "lanekeeper"), ("slow", None), ("stop", None))
FAILSAFE_ARMS = tuple(
    FailSafeArm(mode, fallback, method, confidence)
    for method, confidence in (("gamma", 0.999), ("conformal", 0.99))
    for mode, fallback in _MODES
)


@dataclass(frozen=True)
class Layout:
    """Where the study's files are."""

    out: Path
    docs: Path

    @property
    def campaign(self) -> Path:
        return self.out / "benchmark"

    @property
    def study(self) -> Path:
        return self.out / "study"

    @property
    def selforacle(self) -> Path:
        return self.study / "models" / "selforacle.safetensors"

    @property
    def scored(self) -> Path:
        return self.study / "scored"

    @property
    def calibration(self) -> Path:
        return self.study / "calibration-de5"

    @property
    def results(self) -> Path:
        return self.study / "results"

    @property
    def failsafe(self) -> Path:
        return self.study / "failsafe"

    def failsafe_json(self, arm: FailSafeArm) -> Path:
        return self.failsafe / f"{arm.name}.json"

    @property
    def paper(self) -> Path:
        return self.study / "paper"

    @property
    def stages(self) -> Path:
        return self.study / "stages.json"


def _workbench() -> str:
    here = Path(sys.executable).parent / "workbench"
    return str(here) if here.exists() else "workbench"


def _environment() -> dict[str, str]:
    # one torch thread per process, idle threads that sleep: JOBS processes share the cores
    return {**os.environ, "OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}


def run(args: Sequence[str | Path], stdout: Path | None = None) -> None:
    """Run one ``workbench`` command; exit with its status when it fails."""
    command = [_workbench(), *map(str, args)]
    print("+ workbench " + " ".join(map(str, args)), flush=True)
    with open(stdout, "w") if stdout else open(os.devnull, "w") as out:
        code = subprocess.run(
            command, env=_environment(), stdout=out if stdout else None, check=False
        ).returncode
    if code:
        sys.exit(f"benchmark study: `workbench {' '.join(map(str, args))}` exited with {code}")


def run_parallel(commands: Sequence[Sequence[str | Path]]) -> None:
    """Run ``workbench`` commands side by side; exit when any fails."""
    processes = []
    for args in commands:
        print("+ workbench " + " ".join(map(str, args)) + " &", flush=True)
        processes.append(subprocess.Popen([_workbench(), *map(str, args)], env=_environment()))
    codes = [p.wait() for p in processes]
    if any(codes):
        sys.exit(f"benchmark study: parallel commands exited with {codes}")


def split(items: Sequence[Any], parts: int) -> list[list[Any]]:
    """``items`` dealt round robin into at most ``parts`` non-empty lists."""
    return [list(items[i::parts]) for i in range(max(1, parts)) if items[i::parts]]


def campaign_logs(layout: Layout) -> list[Path]:
    return sorted(layout.campaign.glob("*.mcap"))


def stage_campaign(layout: Layout, jobs: int) -> None:
    run(["simulate", "campaign", CAMPAIGN, "--out", layout.campaign, "--quiet"])


def stage_selforacle(layout: Layout, jobs: int) -> None:
    if layout.selforacle.exists():  # written atomically: present means trained
        print(f"= {layout.selforacle} exists")
        return
    nominal = sorted(layout.campaign.glob("nominal-*.mcap"))
    run(["train", "selforacle", *nominal, "--out", layout.selforacle, *SELFORACLE_TRAINING,
         "--threads", str(jobs), "--quiet"])  # fmt: skip


def _score(layout: Layout, jobs: int, scorers: Sequence[str]) -> None:
    options = [arg for spec in scorers for arg in ("--scorer", spec)]
    run_parallel(
        [["score", *part, *options, "--out", layout.scored, "--quiet"]
         for part in split(campaign_logs(layout), jobs)]
    )  # fmt: skip


def stage_score(layout: Layout, jobs: int) -> None:
    _score(layout, jobs, main_scorers(layout.selforacle))


def stage_sweep(layout: Layout, jobs: int) -> None:
    _score(layout, jobs, SWEEP_SCORERS)


def scored_logs(layout: Layout) -> list[Path]:
    return [layout.scored / log.name for log in campaign_logs(layout)]


def stage_calibrate(layout: Layout, jobs: int) -> None:
    # the thresholds are fitted on the nominal runs alone: evaluate those
    nominal = [log for log in scored_logs(layout) if log.name.startswith("nominal-")]
    run(["evaluate", *nominal, "--scorer", FAILSAFE_SCORER, "--out", layout.calibration,
         "--quiet"])  # fmt: skip


def failsafe_runs() -> list[str]:
    from workbench.sim.campaign import load_campaign

    return [run.name for run in load_campaign(FAILSAFE_CAMPAIGN)]


def _failsafe_command(layout: Layout, arm: FailSafeArm) -> list[str | Path]:
    return ["study", "failsafe", "--campaign", FAILSAFE_CAMPAIGN, "--monitor", FAILSAFE_MONITOR,
            "--calibration", layout.calibration, "--baseline", layout.failsafe / "baseline",
            *arm.options(), "--out", layout.failsafe / arm.name, "--quiet"]  # fmt: skip


def stage_failsafe(layout: Layout, jobs: int) -> None:
    names = failsafe_runs()
    for arm in FAILSAFE_ARMS:
        command = _failsafe_command(layout, arm)
        if jobs > 1:  # the runs side by side, then once in full: every run from its record
            parts = split(names, jobs)
            run_parallel([[*command, *[a for n in part for a in ("--only", n)]] for part in parts])
        run([*command, "--json"], stdout=layout.failsafe_json(arm))


def stage_evaluate(layout: Layout, jobs: int) -> None:
    run(["evaluate", *scored_logs(layout), "--protocol", "both", "--out", layout.results,
         "--quiet"])  # fmt: skip


# RQ4: the study's scorers and DE10 (ensemble size costs linearly; its accuracy needs models)
COST_CASES = ("de5", "de10", "mcd_s32", "selforacle", "thirdeye")


def stage_cost(layout: Layout, jobs: int) -> None:
    cases = [a for case in COST_CASES for a in ("--case", case)]
    run(["bench", "scorers", *cases, "--threads", str(jobs), "--out", layout.results, "--quiet"])


# the score traces published with the paper, where the checkout has them (see README)
PAPER_TRACES = ROOT.parent / "shared" / "icst2024"


def stage_paper(layout: Layout, jobs: int) -> None:
    """The paper's own models on its published traces, both protocols, beside the study."""
    if not (PAPER_TRACES / "results").is_dir():
        print(f"= {PAPER_TRACES} absent: the paper's rows are left out")
        return
    run(["replicate", "icst2024", PAPER_TRACES, "--out", layout.paper, "--no-report", "--quiet"])


def stage_report(layout: Layout, jobs: int) -> None:
    studies = [a for arm in FAILSAFE_ARMS for a in ("--failsafe", layout.failsafe_json(arm))]
    run(["report", layout.results, "--out", layout.docs, *studies, "--quiet"])
    tables = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "study_tables.py"), str(layout.results)],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    write_text(layout.docs / "tables.md", tables)


def stage_figures(layout: Layout, jobs: int) -> None:
    """DOCS/figures.txt: every figure DOCS/README.md quotes, printed from the tables by
    scripts/quoted_figures.py; the figures the README no longer matches are listed (a rerun on
    other hardware may move a digit: the README is then to be read against figures.txt)."""
    studies = [str(layout.failsafe_json(arm)) for arm in FAILSAFE_ARMS]
    command = [sys.executable, str(ROOT / "scripts" / "quoted_figures.py"),
               "--study", str(layout.results), "--failsafe-json", *studies]  # fmt: skip
    if (layout.paper / "run.json").exists():
        command += ["--paper", str(layout.paper)]
    printed = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    write_text(layout.docs / "figures.txt", printed)
    readme = layout.docs / "README.md"
    if readme.exists():
        check = subprocess.run([*command, "--check", str(readme)], capture_output=True, text=True)
        stale = check.stderr.strip().splitlines()
        print(f"= {len(stale)} figures of {readme} not in the regenerated tables")
        for line in stale:
            print(f"  {line}")


def stage_study(layout: Layout, jobs: int) -> None:
    record = study_record(layout, jobs)
    path = layout.docs / "study.json"
    write_text(path, json.dumps(record, indent=2, sort_keys=False) + "\n")
    print(f"wrote {path}: {record['runs']} runs, {record['failures']} failures")


STAGES: dict[str, Callable[[Layout, int], None]] = {
    "campaign": stage_campaign,
    "selforacle": stage_selforacle,
    "score": stage_score,
    "sweep": stage_sweep,
    "calibrate": stage_calibrate,
    "failsafe": stage_failsafe,
    "evaluate": stage_evaluate,
    "cost": stage_cost,
    "paper": stage_paper,
    "report": stage_report,
    "figures": stage_figures,
    "study": stage_study,
}


# ---------------------------------------------------------------------------------------------
# study.json


def scorer_configs(scored_log: Path) -> dict[str, dict[str, Any]]:
    """Label -> the full configuration its derived-log record holds (``name`` first)."""
    from workbench.io.derived import read_scorer_records

    return {
        label: {
            "name": record["scorer"],
            **record["config"],
            "model_sha256": record["model_sha256"],
        }
        for label, record in sorted(read_scorer_records(scored_log).items())
    }


def failsafe_rows(layout: Layout) -> list[dict[str, Any]]:
    """One row per arm: the ``summary`` of ``study failsafe --json`` (it carries ``mode``,
    ``fallback``, ``calibration_method`` and ``confidence``)."""
    from workbench.pipeline.report import read_failsafe_summary

    rows = []
    for arm in FAILSAFE_ARMS:
        path = layout.failsafe_json(arm)
        if path.exists():
            summary = read_failsafe_summary(path, complete=False)  # recorded, not rendered
            rows.append({"arm": arm.name, "mode": arm.mode, **summary})
    return rows


def cost_rows(layout: Layout) -> list[dict[str, Any]]:
    """The scorer cost of the ``cost`` stage: case, batch, median ms per frame, peak RSS."""
    path = layout.results / "bench_scorers.parquet"
    if not path.exists():
        return []
    import polars as pl

    table = pl.read_parquet(path)
    columns = ("case", "batch", "ms_per_frame", "best_ms_per_frame", "peak_rss_mb", "threads")
    keep = [c for c in columns if c in table.columns]
    return table.select(keep).to_dicts()


def study_record(layout: Layout, jobs: int) -> dict[str, Any]:
    """What docs/results/study.json says: the campaign (file, hash, runs, failures, per set),
    the scorers with their configurations, the protocols, the fail-safe rows and the wall
    seconds per stage."""
    from campaign_failures import read_run

    from workbench.evaluation.protocols import get_protocol, protocol_names
    from workbench.io.atomic import sha256_file

    runs = [read_run(log) for log in campaign_logs(layout)]
    per_set: dict[str, dict[str, int]] = {}
    for r in runs:
        counts = per_set.setdefault(r.set, {"runs": 0, "failures": 0, "frames": 0})
        counts["runs"] += 1
        counts["failures"] += r.failures
        counts["frames"] += r.frames
    results = json.loads((layout.results / "run.json").read_text())
    return {
        "study": "benchmark study v2 (scripts/benchmark_study.py)",
        "campaign": {"file": str(CAMPAIGN), "sha256": sha256_file(ROOT / CAMPAIGN)},
        "runs": len(runs),
        "failures": sum(r.failures for r in runs),
        "frames": sum(r.frames for r in runs),
        "sets": per_set,
        "scorers": scorer_configs(scored_logs(layout)[0]),
        "protocols": list(protocol_names()),
        "protocol_aliases": {a: p for p in protocol_names() for a in get_protocol(p).aliases},
        "evaluation": {k: results["config"].get(k) for k in ("confidences", "ttfs", "aggregation")},
        "failsafe_campaign": {
            "file": str(FAILSAFE_CAMPAIGN),
            "sha256": sha256_file(ROOT / FAILSAFE_CAMPAIGN),
            "monitor": FAILSAFE_MONITOR,
        },
        "failsafe": failsafe_rows(layout),
        "cost": cost_rows(layout),
        "jobs": jobs,
        "stages": stage_rates(layout, sum(r.frames for r in runs)),
    }


# the stages that pass over every frame of the campaign once (score: through all its scorers)
FRAME_STAGES = ("campaign", "score", "sweep", "evaluate")


def stage_rates(
    layout: Any, frames: int, frame_stages: Sequence[str] = FRAME_STAGES
) -> dict[str, Any]:
    """The layout's stages.json, with ``frames_per_s`` (the campaign's frames over the stage's
    wall seconds) beside each stage of ``frame_stages`` that ran."""
    stages = json.loads(layout.stages.read_text()) if layout.stages.exists() else {}
    for name, entry in stages.items():
        if name in frame_stages and entry["wall_s"] > 0:
            entry["frames_per_s"] = round(frames / entry["wall_s"], 1)
    return stages


# ---------------------------------------------------------------------------------------------


def write_text(path: Path, text: str) -> None:
    """Write ``path`` atomically (a temporary file renamed into place), as the workbench does."""
    from workbench.io.atomic import atomic_output

    with atomic_output(path, "w") as handle:
        handle.write(text)


def record_stage(layout: Layout, stage: str, seconds: float) -> None:
    """Add ``seconds`` to the stage's wall time in OUT/study/stages.json (atomically)."""
    stages = json.loads(layout.stages.read_text()) if layout.stages.exists() else {}
    entry = stages.setdefault(stage, {"wall_s": 0.0, "invocations": 0})
    entry["wall_s"] = round(entry["wall_s"] + seconds, 1)
    entry["invocations"] += 1
    write_text(layout.stages, json.dumps(stages, indent=1) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"), help="work folder")
    parser.add_argument("--docs", type=Path, default=Path("docs/results"))
    parser.add_argument("--jobs", type=int, default=2, help="parallel processes")
    parser.add_argument("--only", choices=list(STAGES), action="append", help="these stages")
    parser.add_argument("--list", action="store_true", help="print the stages and exit")
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join(STAGES))
        return 0
    os.chdir(ROOT)
    layout = Layout(args.out, args.docs)
    started = time.perf_counter()
    for stage in args.only or list(STAGES):
        print(f"[{time.perf_counter() - started:7.0f} s] {stage}", flush=True)
        t0 = time.perf_counter()
        STAGES[stage](layout, args.jobs)
        if stage != "study":
            record_stage(layout, stage, time.perf_counter() - t0)
    print(f"[{time.perf_counter() - started:7.0f} s] done")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
