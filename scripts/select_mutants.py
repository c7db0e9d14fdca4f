"""Keep the mutants that still drive: each candidate drives one lap of the default track in
nominal weather; a mutant is kept when it completes part of the lap (at least ``--min-laps``,
~23 m at 0.05, before its first failure) and fails at most ``--max-failures`` times in it (the
simulator puts a car back on the road after each failure; a model that leaves it every few
seconds does not drive). The point of a mutant is a model that drives but fails sometimes.

    .venv/bin/python scripts/select_mutants.py out/mutants/*.safetensors \\
        --keep-into sample_logs/models/mutants
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch

from workbench.pipeline.train import drive_check


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("candidates", nargs="+", type=Path)
    parser.add_argument("--keep-into", type=Path, required=True)
    parser.add_argument("--min-laps", type=float, default=0.05)
    parser.add_argument("--max-failures", type=int, default=5)
    parser.add_argument("--laps", type=float, default=1.0)
    parser.add_argument(
        "--max-keep", type=int, default=3, help="keep at most this many (sample_logs size budget)"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    kept = 0
    print(
        f"{'mutant':40s} {'laps':>5s} {'fail':>4s} {'before 1st':>10s} {'mean|cte|':>9s}  verdict"
    )
    for path in args.candidates:
        check = drive_check(path, laps=args.laps)
        drives = (
            check.laps_before_first_failure >= args.min_laps and check.failures <= args.max_failures
        )
        keep = drives and kept < args.max_keep
        if keep:
            verdict = "kept"
        elif check.laps_before_first_failure < args.min_laps:
            verdict = "dropped: fails too soon"
        elif not drives:
            verdict = "dropped: fails too often"
        else:
            verdict = "dropped: enough kept"
        print(
            f"{path.stem:40s} {check.laps:5.2f} {check.failures:4d} "
            f"{check.laps_before_first_failure:10.2f} {check.mean_abs_cte:9.2f}  {verdict}"
        )
        if keep:
            kept += 1
            args.keep_into.mkdir(parents=True, exist_ok=True)
            for suffix in (".safetensors", ".json"):
                shutil.copy2(
                    path.with_suffix(suffix), args.keep_into / path.with_suffix(suffix).name
                )
    if not kept:
        sys.exit("no mutant still drives part of a lap")


if __name__ == "__main__":
    main()
