#!/usr/bin/env bash
# The fail-safe cost study of docs/failsafe.md (issue 27): calibration, then one
# `workbench study failsafe` per trigger and confidence level on campaigns/failsafe.toml, all
# `handover` with the default lanekeeper fallback, sharing one baseline arm.
#
#   nohup nice -n 10 scripts/failsafe_cost_study.sh > out/fs-run.log 2>&1 &
#
# Resumable: the calibration campaign skips recorded runs, each arm whose JSON exists is
# skipped, and an interrupted study resumes per run (its records in out/<arm>/). Order: what the
# verdict needs first (the monitor at Gamma 0.999, the random trigger at the monitor's measured
# handover share S of failure-free anomalous driving, the condition trigger at its default
# level), then the held-out nominal driving, more confidence levels, the privileged expert.
# One process at a time (--threads 1): about 1.5 min per run on a loaded shared 2-core machine.
set -u
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
WB=.venv/bin/workbench
log() { echo "$(date -u +%T) $*"; }
log calibration simulate
$WB simulate campaign campaigns/failsafe-calibration.toml --out out/fs-calibration --quiet || exit 1
if [ ! -f out/fs-scored/.done ]; then
  log score
  $WB score out/fs-calibration/*.mcap --scorer deep_ensemble --out out/fs-scored --quiet || exit 1
  touch out/fs-scored/.done
fi
if [ ! -f out/fs-results/.done ]; then
  log evaluate
  $WB evaluate out/fs-scored/*.mcap --out out/fs-results --quiet || exit 1
  touch out/fs-results/.done
fi
COMMON=(study failsafe --campaign campaigns/failsafe.toml --monitor deep_ensemble
        --calibration out/fs-results --baseline out/fs-baseline --failsafe handover --json --quiet)
# the 6 failing runs and 10 of the 16 failure-free ones (one per condition: the 10 m/s repeats
# of the ramped conditions, the 8 m/s grip controls and the second mutant left out for time)
ANOM=(--only ramp-fog-6ms --only ramp-fog-10ms-0m --only ramp-night-snow --only ramp-snow-8ms
      --only grip-rain-1-11ms --only grip-snow-0.2-12ms --only fixed- --only 8ms-90m
      --only grip-rain-1-6ms --only change_label-0.5)
HALF=("${ANOM[@]}" --only heldout-lake-normal-90m --only heldout-lake-reverse-270m
      --only heldout-twisty-normal-120m --only 45m-2laps)
ALL=("${ANOM[@]}" --only heldout-)
arm() {  # JSON name, out folder, extra options
  local name=$1 folder=$2
  shift 2
  if [ -s "out/$name.json" ]; then log "$name done"; return 0; fi
  log "$name start"
  if $WB "${COMMON[@]}" --out "out/$folder" "$@" > "out/$name.json.tmp" 2> "out/$name.err"; then
    mv "out/$name.json.tmp" "out/$name.json" && log "$name end"
  else
    log "$name FAILED (out/$name.err)"
  fi
}
share() {
  .venv/bin/python -c "import json, sys; s = json.load(open(sys.argv[1]))['summary']; \
print(round(s['anomalous_failure_free']['handover_share'], 3))" "$1"
}
arm fs-hl-monitor-0.999-anomalous fs-hl-monitor-0.999 "${ANOM[@]}"
S=$(share out/fs-hl-monitor-0.999-anomalous.json)
log "monitor failure-free handover share $S"
arm "fs-hl-random-$S-anomalous" "fs-hl-random-$S" --trigger random --handover-share "$S" "${ANOM[@]}"
arm fs-hl-condition-anomalous fs-hl-condition --trigger condition "${ANOM[@]}"
arm fs-hl-monitor-0.999-half fs-hl-monitor-0.999 "${HALF[@]}"
arm fs-hl-monitor-0.999 fs-hl-monitor-0.999 "${ALL[@]}"
arm fs-hl-condition fs-hl-condition --trigger condition "${ALL[@]}"
arm fs-hl-monitor-0.9999-anomalous fs-hl-monitor-0.9999 --confidence 0.9999 "${ANOM[@]}"
arm fs-hl-monitor-0.99-anomalous fs-hl-monitor-0.99 --confidence 0.99 "${ANOM[@]}"
arm fs-hl-random-0.1-anomalous fs-hl-random-0.1 --trigger random --handover-share 0.1 "${ANOM[@]}"
arm fs-hl-monitor-0.99999-anomalous fs-hl-monitor-0.99999 --confidence 0.99999 "${ANOM[@]}"
arm fs-he-monitor-0.999 fs-he-monitor-0.999 --fallback expert "${ALL[@]}"
log all done
