#!/usr/bin/env bash
# The benchmark study: the benchmark campaign through score, evaluate and report, the report
# committed under docs/results/ (see docs/results/README.md for the findings).
#
#   scripts/benchmark_study.sh                  # from the repository root
#   OUT=out CAMPAIGN=out/benchmark JOBS=2 scripts/benchmark_study.sh
#
# 1. records the campaign (campaigns/benchmark.toml; resumable, ~1 h here under load);
# 2. trains the SelfOracle VAE on the campaign's nominal runs;
# 3. scores its runs (every nominal, ramped, grip and mutant run, and the fixed-intensity runs
#    on the default track) with DE5, MC-Dropout and the two baselines, in JOBS parallel
#    processes (one torch thread each);
# 4. evaluates with the corrected protocol and writes the report into docs/results/.
#
# CPU budget: the MC-Dropout and SmoothGrad sample counts are halved (S=16, n=10) from the
# paper's S=32 and n=20 so that scoring fits in about a quarter of an hour on this 2-core machine.
set -euo pipefail
cd "$(dirname "$0")/.."

WB=${WB:-.venv/bin/workbench}
OUT=${OUT:-out}
JOBS=${JOBS:-2}
CAMPAIGN=${CAMPAIGN:-$OUT/benchmark}
STUDY="$OUT/study"
export OMP_NUM_THREADS=1

started=$(date +%s)
step() { echo "[$(( $(date +%s) - started )) s] $*"; }

step "campaign"
$WB simulate campaign campaigns/benchmark.toml --out "$CAMPAIGN" --quiet

step "SelfOracle on the nominal runs"
if [ ! -f "$STUDY/models/selforacle.safetensors" ]; then
    $WB train selforacle "$CAMPAIGN"/nominal-*.mcap --out "$STUDY/models/selforacle.safetensors" --epochs 4 --every 3 --quiet
fi

logs=("$CAMPAIGN"/nominal-*.mcap "$CAMPAIGN"/ramp-*.mcap "$CAMPAIGN"/grip-*.mcap
      "$CAMPAIGN"/mutant-*.mcap "$CAMPAIGN"/fixed-*-lake.mcap)
SCORERS=(--scorer deep_ensemble --scorer "mc_dropout:samples=16" --scorer "selforacle:model=$STUDY/models/selforacle.safetensors" --scorer "thirdeye:smooth_samples=10")

step "score ${#logs[@]} runs in $JOBS processes"
pids=()
for ((job = 0; job < JOBS; job++)); do
    part=()
    for ((i = job; i < ${#logs[@]}; i += JOBS)); do part+=("${logs[$i]}"); done
    $WB score "${part[@]}" "${SCORERS[@]}" --out "$STUDY/scored" --quiet &
    pids+=($!)
done
for pid in "${pids[@]}"; do wait "$pid"; done

step "evaluate"
$WB evaluate "$STUDY"/scored/*.mcap --out "$STUDY/results" --quiet
step "report"
$WB report "$STUDY/results" --out docs/results
step "done"
