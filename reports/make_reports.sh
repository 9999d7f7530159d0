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
# The reference reports (what each command printed: reports/*/profile-output.txt) and the CI gate's
# baseline (3 episodes, seed 0, the default energy estimators; `spikeprof check --help`).
profile() { echo "\$ spikeprof profile $*"; spikeprof profile "$@" 2>/dev/null; }
profile models/ann-highway.pt models/ssa-highway.pt models/ttsa-highway.pt models/dqn-4frame-highway.pt \
  models/dqn-1frame-highway.pt --env highway --episodes 20 --seed 0 --out reports/highway --format md \
  > reports/highway/profile-output.txt
profile models/ann-roundabout.pt models/ssa-roundabout.pt models/ttsa-roundabout.pt --env roundabout \
  --episodes 20 --seed 0 --out reports/roundabout --format md > reports/roundabout/profile-output.txt
# Every estimator side by side on the highway nets (what each says about ANN vs SSA vs TTSA).
mkdir -p reports/highway-estimators
profile models/ann-highway.pt models/ssa-highway.pt models/ttsa-highway.pt --env highway --episodes 20 \
  --seed 0 --out reports/highway-estimators --format md --energy-model paper,compute,simple,memory:dense \
  --energy-model memory:event,lemaire,lemaire-exact,hardware:loihi,hardware:truenorth,hardware:spinnaker2 \
  > reports/highway-estimators/profile-output.txt
spikeprof check models/*.pt --baseline reports/baseline.json --write-baseline --episodes 3 --seed 0
