"""Time `replicate icst2024 --protocol icst2024` at 35 fps against a plain-loop reference.

Usage: .venv/bin/python bench/bench_replicate.py [DATA_DIR] [--repeat N] [--fps 35]
[--before CHECKOUT]

The reference is the faithful protocol written as the replication package writes it
(``evaluate_models_fixed_fps.py``: ``compute_fp_and_tn`` and ``compute_tp_and_fn``), in plain
Python loops over windows and failures, one Gamma fit per model and calibration run: it reads the
score CSVs and returns the thresholds and the detected / missed / undetectable counts of every
(model, simulation, confidence, TTF). It is given the off-track runs that `replicate` rebuilds
(rebuilt once, outside its timing), while `replicate` rebuilds them itself, evaluates the
reference ``always_anomalous`` beside the six models and writes every table (frames, windows,
failures, summary, AUCs, alarms, operating points, comparisons, conformance) as Parquet, without
the report. Both run in this process after one warm-up each (imports, scipy), so neither side
counts the start-up of a process; they alternate, and the counts and thresholds of the package's
models are checked to be equal before anything is printed. Wall time and the process's CPU time
are printed: on a shared machine the CPU time drifts less.

``--before CHECKOUT`` (a worktree of another commit, e.g. ``git worktree add --detach
/tmp/before COMMIT``) also times that commit's ``replicate`` with the same options, in a child
process that imports the package from CHECKOUT (one warm-up run there, then one timed run per
round), in the same rounds as the two above, so that all three ratios come from one run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import polars as pl

from workbench.evaluation import offtrack
from workbench.evaluation.references import ALWAYS_ANOMALOUS
from workbench.io import icst2024, icst2024_published
from workbench.pipeline.replicate import ReplicateOptions, rebuilt_off_track, replicate_icst2024

DEFAULT = Path(__file__).resolve().parents[1] / ".." / "shared" / "icst2024"


def package_threshold(scores: np.ndarray, fps: int, confidences: tuple[float, ...]) -> list:
    """``compute_fp_and_tn``: trim, rolling mean over ``fps`` frames, window maxima, Gamma."""
    from scipy.stats import gamma

    n = scores.size
    windows = n // fps
    if n % fps:
        scores = scores[: windows * fps + 1]
    cumsum = np.concatenate([[0.0], np.cumsum(scores)])
    smoothed = np.empty(scores.size)
    for i in range(scores.size):
        lo = max(0, i - fps + 1)
        smoothed[i] = (cumsum[i + 1] - cumsum[lo]) / (i + 1 - lo)
    maxima = []
    for i in range(scores.size):
        if (i > 0 and i % fps == 0) or i == scores.size - 1:
            maxima.append(smoothed[max(0, i - fps) : i].max())
    values = np.asarray(maxima)
    shape, loc, scale = gamma.fit(values[values != 0], floc=0)
    return [float(gamma.ppf(c, shape, loc=loc, scale=scale)) for c in confidences]


def package_failures(
    off_track: np.ndarray, onsets: list[int], scores: np.ndarray, fps: int, ttf: int
) -> tuple[list[int], list[float]]:
    """``compute_tp_and_fn`` for one TTF: per failure, undetectable (None) or the maximum over
    its window and the windows of every earlier detectable failure."""
    work = off_track.astype(np.int64)
    a, b = fps * ttf, fps * (ttf - 1)
    window_frames: list[int] = []
    undetectable, compared = [], []
    for onset in onsets:
        if onset - a < 0 or work[onset - a : onset - b + 1].sum() > 2:
            undetectable.append(onset)
            compared.append(None)
            continue
        work[onset - a : onset - b + 1] = 1
        window_frames.extend(range(onset - a, onset - b))
        compared.append(float(scores[window_frames].max()))
    return undetectable, compared


def reference(data_dir: Path, onsets: dict, runs: offtrack.RebuiltRuns, fps: int) -> dict:
    """(model, simulation, confidence, ttf) -> (detected, missed, undetectable), and
    (model, benchmark, confidence) -> threshold."""
    files = icst2024.find_score_files(data_dir)
    options = ReplicateOptions()
    counts, thresholds = {}, {}
    for model in sorted(files["model"].unique().to_list()):
        mine = {r["simulation"]: r for r in files.filter(pl.col("model") == model).to_dicts()}
        fitted = {}
        for benchmark, nominal in icst2024.calibration_for(fps).items():
            if nominal[0] not in mine:
                continue
            key = nominal[0]
            if key not in fitted:
                scores = icst2024.read_scores(mine[key]["path"])
                fitted[key] = package_threshold(scores, fps, options.confidences)
            for c, t in zip(options.confidences, fitted[key], strict=True):
                thresholds[(model, benchmark, c)] = t
        for name, row in mine.items():
            if name not in onsets or (model, row["benchmark"], options.confidences[0]) not in (
                thresholds
            ):
                continue
            scores = icst2024.read_scores(row["path"])
            off = offtrack.off_track_series(scores.size, onsets[name], runs.runs[name])
            for ttf in options.ttfs:
                undetectable, compared = package_failures(off, onsets[name], scores, fps, int(ttf))
                for c in options.confidences:
                    t = thresholds[(model, row["benchmark"], c)]
                    detected = sum(1 for s in compared if s is not None and s >= t)
                    missed = sum(1 for s in compared if s is not None and s < t)
                    counts[(model, name, c, ttf)] = (detected, missed, len(undetectable))
    return {"counts": counts, "thresholds": thresholds}


# The child process: the editable install's finder removed so that CHECKOUT's package is
# imported; prints the wall and CPU seconds of each run after the first (its warm-up).
_CHILD = """
import json, sys, tempfile, time
from pathlib import Path
checkout, data_dir, fps, runs = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__module__
                    and "editable" not in getattr(f, "__name__", "")]
sys.path.insert(0, checkout)
import workbench.pipeline.replicate as replicate
assert replicate.__file__.startswith(checkout), replicate.__file__
options = replicate.ReplicateOptions(protocols=("icst2024",), fps=fps)
times = []
with tempfile.TemporaryDirectory() as tmp:
    for i in range(runs):
        t, c = time.perf_counter(), time.process_time()
        replicate.replicate_icst2024(data_dir, Path(tmp) / str(i), options)
        times.append((time.perf_counter() - t, time.process_time() - c))
print(json.dumps(times[1:]))
"""


def time_before(checkout: Path, data_dir: Path, fps: int) -> tuple[float, float]:
    """(wall, CPU) seconds of one run of CHECKOUT's ``replicate``, after a warm-up run."""
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(checkout.resolve()), str(data_dir), str(fps), "2"],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise SystemExit(f"{checkout}: replicate failed:\n{done.stderr[-2000:]}")
    return tuple(json.loads(done.stdout.strip().splitlines()[-1])[0])


def replicated(out: dict[str, pl.DataFrame]) -> dict:
    """The same two mappings from `replicate`'s tables, of the package's models (replicate
    also evaluates the reference ``always_anomalous``, which the loop does not)."""
    counts = {}
    failures = (
        out["failures"]
        .filter(pl.col("model") != ALWAYS_ANOMALOUS)
        .group_by("model", "simulation", "confidence", "ttf")
        .agg(
            (pl.col("outcome") == o).sum().alias(o) for o in ("detected", "missed", "undetectable")
        )
    )
    for r in failures.iter_rows(named=True):
        key = (r["model"], r["simulation"], r["confidence"], r["ttf"])
        counts[key] = (r["detected"], r["missed"], r["undetectable"])
    thresholds = {
        (r["model"], r["benchmark"], r["confidence"]): r["threshold"]
        for r in out["thresholds"].iter_rows(named=True)
    }
    return {"counts": counts, "thresholds": thresholds}


def check_equal(mine: dict, theirs: dict) -> None:
    """Raise unless the counts agree exactly and the thresholds to 1e-12 (relative)."""
    if mine["counts"] != theirs["counts"]:
        differ = [k for k in theirs["counts"] if mine["counts"].get(k) != theirs["counts"][k]]
        raise SystemExit(f"counts differ in {len(differ)} rows, e.g. {differ[:3]}")
    for key, t in theirs["thresholds"].items():
        if abs(mine["thresholds"][key] - t) > 1e-12 * abs(t):
            raise SystemExit(f"threshold {key}: replicate {mine['thresholds'][key]}, loop {t}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("data_dir", nargs="?", default=str(DEFAULT))
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--fps", type=int, default=35)
    parser.add_argument("--before", type=Path, default=None)
    args = parser.parse_args()
    data_dir = Path(args.data_dir)
    options = ReplicateOptions(protocols=("icst2024",), fps=args.fps)

    onsets = icst2024.read_failures(data_dir, prefer=f"{args.fps}_fps")
    published = icst2024_published.read_published_results(
        icst2024_published.published_folder(data_dir, args.fps)
    )
    runs = rebuilt_off_track(onsets, published, options)

    names = ["replicate", "loop"] + (["before"] if args.before else [])
    times: dict[str, list[float]] = {name: [] for name in names}
    cpu: dict[str, list[float]] = {name: [] for name in names}
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(args.repeat + 1):  # the first round is the warm-up
            if args.before and repeat > 0:
                before_s, before_cpu = time_before(args.before, data_dir, args.fps)
                times["before"].append(before_s)
                cpu["before"].append(before_cpu)
            t, c = time.perf_counter(), time.process_time()
            run = replicate_icst2024(data_dir, Path(tmp) / f"r{repeat}", options)
            replicate_s, replicate_cpu = time.perf_counter() - t, time.process_time() - c
            t, c = time.perf_counter(), time.process_time()
            loop = reference(data_dir, onsets, runs, args.fps)
            loop_s, loop_cpu = time.perf_counter() - t, time.process_time() - c
            if repeat == 0:
                check_equal(replicated(run.tables), loop)
                continue
            times["replicate"].append(replicate_s)
            times["loop"].append(loop_s)
            cpu["replicate"].append(replicate_cpu)
            cpu["loop"].append(loop_cpu)
    n_rows = len(loop["counts"])
    print(
        f"{len(run.models)} models, {n_rows} (model, simulation, confidence, TTF) rows at"
        f" {args.fps} fps; replicate and the loop agree on every count and threshold"
    )
    for kind, table in (("wall", times), ("cpu", cpu)):
        for name, values in table.items():
            print(
                f"{name} ({kind}): best {min(values):.2f} s, median {np.median(values):.2f} s"
                f" of {args.repeat}"
            )
        for name in names:
            if name == "loop":
                continue
            print(
                f"{name} / loop ({kind}): {min(table[name]) / min(table['loop']):.2f} (best),"
                f" {np.median(table[name]) / np.median(table['loop']):.2f} (median)"
            )


if __name__ == "__main__":
    main()
