#!/usr/bin/env bash
# Regenerates every table and figure of experiments/study/RESULTS.md from the sweep folders.
# Run the sweeps first (PLAN.md), then, from the repository root:
#
#   bash experiments/study/report.sh [PART ...]      # parts: maze replay goalgan domains
#
# Each report lands in report/study/<name>/ (index.html, tables.md, figures/); the figures that
# RESULTS.md shows are copied into experiments/study/figures/ as 128-colour PNGs (small in git).
set -euo pipefail
RUNS=runs/study
OUT=report/study
FIGURES=experiments/study/figures
mkdir -p "$FIGURES"

report() {  # report NAME DIR...: one report of the given sweep folders or cells
  local name=$1; shift
  zone report "$@" -o "$OUT/$name"
}

keep() {  # keep REPORT FIGURE NAME: copy a report's figure into the results' folder
  python -c "import sys; from PIL import Image; Image.open(sys.argv[1]).convert('RGB').quantize(128).save(sys.argv[2], optimize=True)" \
    "$OUT/$1/figures/$2.png" "$FIGURES/$3.png"
}

maze() {
  local m=$RUNS/maze
  report maze "$m"
  report claim1 "$m/paired" "$m/paired+reject" "$m/paired+grad" "$m/paired+reject+grad" "$m/grad-only"
  keep claim1 solve_rate claim1_solve_rate
  keep claim1 zone claim2_zone
  keep claim1 walls claim2_walls
  report claim6 "$m/paired+reject" "$m/paired+reject__reject.filter_teacher=False"
  keep claim6 solve_rate claim6_solve_rate
  report claim7 "$m/paired+grad" "$m/paired+grad__grad.signal=update"
  keep claim7 solve_rate claim7_solve_rate
  report claim8 "$m/paired" "$m/paired__ppo.bootstrap_time_limits=True__ppo.bootstrap_rollout_end=True"
  keep claim8 solve_rate claim8_solve_rate
}

replay() {
  local r=$RUNS/replay
  report replay "$r"
  for teacher in robust-plr accel sfl; do
    report "claim9_$teacher" "$r/$teacher" "$r/$teacher+reject" "$r/$teacher+grad" "$r/$teacher+reject+grad"
    keep "claim9_$teacher" solve_rate "claim9_${teacher}_solve_rate"
  done
}

goalgan() {
  report goalgan "$RUNS/goalgan"
  keep goalgan coverage claim3_coverage
}

domains() {
  report domains "$RUNS/domains"
  keep domains point-mass_ood_success claim4_ood_success
  keep domains point-mass_zone claim4_zone
}

parts=("$@")
[ ${#parts[@]} -eq 0 ] && parts=(maze replay goalgan domains)
for part in "${parts[@]}"; do
  "$part"
done
