#!/usr/bin/env bash
# Regenerate everything in sample_logs/: the driving models and the short demo logs.
#
#   scripts/make_sample_logs.sh            # from the repository root
#   WORK=out/sample_build scripts/make_sample_logs.sh
#
# 1. records the expert's training data (campaigns/training.toml, ~6,100 frames) into $WORK;
# 2. trains the 5-member DAVE-2 ensemble (seeds 0..4) -> sample_logs/models/dave2-de5/;
# 3. trains the MC-Dropout DAVE-2 (dropout 0.1 after every hidden layer, seed 100)
#    -> sample_logs/models/dave2-mcd.safetensors;
# 4. trains the mutant candidates (seed 0, the nominal recipe plus one fault each) into
#    $WORK/mutants and keeps, in sample_logs/models/mutants/, those that still drive part of a
#    lap (scripts/select_mutants.py);
# 5. records the demo logs (campaigns/sample_logs.toml) into sample_logs/.
#
# Every step is deterministic for a given machine (seeded); the simulation steps are
# resumable (a log recorded with the same spec and model hash is kept). Time here (2 shared
# CPU cores): see docs/models.md.
set -euo pipefail
cd "$(dirname "$0")/.."

WB=${WB:-.venv/bin/workbench}
PY=${PY:-.venv/bin/python}
WORK=${WORK:-out/sample_build}
MODELS=sample_logs/models
# The training recipe of the shipped models: the paper's (Adam 1e-4, MSE, batch 128, 80/20
# split, 60 % augmented, early stopping) with every 2nd frame and at most 10 epochs, to fit
# the CPU budget of this machine.
RECIPE=(--every 2 --epochs 10 --patience 3 --threads 1)
MUTANTS=(${MUTANTS:-change_label:0.5 change_epochs:1 change_label:0.3})
export OMP_NUM_THREADS=1

started=$(date +%s)
step() { echo "[$(( $(date +%s) - started )) s] $*"; }

step "training data"
$WB simulate campaign campaigns/training.toml --out "$WORK/training" --quiet
TRAIN=("$WORK"/training/train-*.mcap)

step "DAVE-2 ensemble of 5"
rm -rf "$MODELS/dave2-de5"
$WB train dave2 "${TRAIN[@]}" --out "$MODELS/dave2-de5" --members 5 --seed 0 "${RECIPE[@]}" --quiet

step "MC-Dropout DAVE-2"
$WB train dave2 "${TRAIN[@]}" --out "$MODELS/dave2-mcd.safetensors" --dropout 0.1 --seed 100 "${RECIPE[@]}" --quiet

step "mutants: ${MUTANTS[*]}"
mkdir -p "$WORK/mutants"
candidates=()
for mutant in "${MUTANTS[@]}"; do
    name=$(echo "$mutant" | tr ':=' '--')
    $WB train dave2 "${TRAIN[@]}" --out "$WORK/mutants/$name.safetensors" --mutant "$mutant" --seed 0 "${RECIPE[@]}" --quiet
    candidates+=("$WORK/mutants/$name.safetensors")
done
rm -rf "$MODELS/mutants"
$PY scripts/select_mutants.py "${candidates[@]}" --keep-into "$MODELS/mutants"

step "demo logs"
$WB simulate campaign campaigns/sample_logs.toml --out sample_logs --quiet

step "done"
du -sh sample_logs "$MODELS"
