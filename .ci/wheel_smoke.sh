#!/usr/bin/env bash
# The tool as a user installs it: build the wheel, install it with its dependencies into a
# fresh virtual environment (torch from the 2.13 CPU line first, as the Makefile does), and run
# the README's commands from a folder outside the checkout (with one ingest of another tool's
# recording and one ONNX score). Also checks that site-packages holds
# no top-level `cli` and that nothing is written into the installed package data.
#
#   bash .ci/wheel_smoke.sh        # from anywhere; PYTHON=python3.11 by default
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
PYTHON="${PYTHON:-python3.11}"
WORK="$(mktemp -d -t workbench-wheel.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT
started=$SECONDS
step() { printf '[wheel smoke %3ds] %s\n' "$((SECONDS - started))" "$*"; }

step "a new virtual environment; build the wheel"
"$PYTHON" -m venv "$WORK/venv"
py="$WORK/venv/bin/python"
# from a copy of the files a clone would have (plus uncommitted ones): no stale build/ folder
# of the checkout can slip old modules into the wheel, and nothing is written into the checkout
mkdir "$WORK/src"
git -C "$REPO" ls-files -z --cached --others --exclude-standard \
    | (cd "$REPO" && xargs -0 tar -cf - --ignore-failed-read) | tar -xf - -C "$WORK/src"
"$py" -m pip wheel --quiet --no-deps "$WORK/src" -w "$WORK/dist" 2>"$WORK/build.log" \
    || { cat "$WORK/build.log"; exit 1; }
wheel=("$WORK"/dist/*.whl)
size=$(stat -c %s "${wheel[0]}")
step "$(basename "${wheel[0]}"): $((size / 1000000)) MB"
if ((size > 25 * 1000 * 1000)); then echo "wheel over 25 MB"; exit 1; fi

step "install it with its dependencies"
pip=("$py" -m pip install --quiet --no-compile)
"${pip[@]}" "torch==2.13.0"
"${pip[@]}" "${wheel[0]}"
site="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
if [ -e "$site/cli" ]; then echo "site-packages holds a top-level cli: $site/cli"; exit 1; fi
touch "$WORK/installed"

# from a folder outside the checkout, with only the installed tool on PATH
mkdir "$WORK/user" && cd "$WORK/user"
export PATH="$WORK/venv/bin:$PATH"
wb() { step "workbench $*"; workbench "$@"; }

wb info
workbench info --json | "$py" -c '
import json, sys
found = json.load(sys.stdin)
assert found["layout"] == "installed", found
assert found["schemas"].startswith(sys.argv[1]), found["schemas"]
assert "sample:dave2-de5" in found["shipped_models"], found["shipped_models"]
' "$site"
wb simulate --duration 3 --out sim.mcap --quiet
wb info sim.mcap
wb samples --out samples
wb ingest udacity samples/udacity-example --out example.mcap --benchmark udacity-demo --quiet
wb ingest donkey samples/foreign/donkey-tub --out donkey --split-sessions --quiet
wb ingest ros2 samples/foreign/ros2-bag --out bag.mcap --camera /camera/compressed \
    --steering /steering --off-track /off_track --quiet
workbench info bag.mcap --json | "$py" -c '
import json, sys
[summary] = json.load(sys.stdin)
assert (summary["frames"], summary["failures"]) == (20, 1), summary
'
# the single-pass predictors fitted on the nominal run (into ./models, where they look), scored
# in the same call as DE5 and evaluated with it (the bag is the anomalous run; one benchmark)
wb train laplace sim.mcap --quiet
wb train feature-knn sim.mcap --quiet
wb score sim.mcap bag.mcap --scorer deep_ensemble --scorer laplace --scorer feature_knn \
    --scorer feature_mahalanobis --scorer metamorphic --out scored --quiet
wb evaluate scored/sim.mcap scored/bag.mcap --benchmark smoke --out results --quiet
"$py" -c '
import polars as pl
summary = pl.read_parquet("results/summary.parquet")
found = sorted(summary.filter(pl.col("kind") == "method")["scorer"].unique())
assert found == ["de5", "knn20", "laplace", "mahalanobis", "metamorphic"], found
assert "always_anomalous" in summary["scorer"].to_list()  # the reference beside them
'
workbench info scored/sim.mcap --json | "$py" -c '
import json, sys
[summary] = json.load(sys.stdin)
hashes = summary["scorers"]["de5"]["model_sha256"]
assert sorted(hashes) == [f"sample:dave2-de5/member_0{i}.safetensors" for i in range(5)], hashes
'
wb export onnx sample:dave2-de5 --out de5-onnx --quiet
wb score sim.mcap --scorer deep_ensemble:model=de5-onnx,label=de5onnx --out scored-onnx --quiet
"$py" -c '
import sys
import numpy as np
from workbench.io import read_frame_table
torch_, onnx_ = (read_frame_table(f"{d}/sim.mcap").df for d in ("scored", "scored-onnx"))
difference = np.abs(torch_["score:de5"].to_numpy() - onnx_["score:de5onnx"].to_numpy()).max()
assert difference < 1e-5, difference
'

written="$(find "$site/workbench" -newer "$WORK/installed" -not -name '*.pyc' -not -type d)"
if [ -n "$written" ]; then echo "written into the installed package: $written"; exit 1; fi
echo "wheel smoke: passed in $((SECONDS - started)) s"
