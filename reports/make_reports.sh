#!/usr/bin/env bash
# Rebuild models/ and reports/ from finished training runs in runs/ (see models/README.md for the
# training commands). Usage: bash reports/make_reports.sh RUN_NAME ...   e.g. ann-highway-s0
set -euo pipefail
cd "$(dirname "$0")/.."
export SDL_VIDEODRIVER=dummy MPLBACKEND=Agg
for run in "$@"; do
  name=${run%-s0}
  cp "runs/$run/model.pt" "models/$name.pt"
  mkdir -p "reports/runs/$run"
  cp "runs/$run/eval.csv" "runs/$run/train.csv" "runs/$run/config.json" "reports/runs/$run/"
  spikeprof evaluate "models/$name.pt" --episodes 20 --seed 0 --out "reports/runs/$run/evaluate-20ep-seed0.csv"
done
