#!/usr/bin/env bash
# Rebuild models/ and reports/ from the sweeps' seed-0 trials (reports/sweep-*/trials/*-s0) and
# rerun every reference profile, the training curves and the CI gate's baseline.
# Usage: bash reports/make_reports.sh
# Checkpoints are not committed in the sweeps, so this runs on the machine that trained the trials
# (or after `spikeprof sweep` retrained them). The uni-modal DQN baselines and the idle rows stay as
# they are (models/README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
export SDL_VIDEODRIVER=dummy MPLBACKEND=Agg
for scenario in highway roundabout; do
  for variant in ann ssa ttsa; do
    trial="reports/sweep-$scenario/trials/$variant-s0"
    if [ ! -f "$trial/model.pt" ]; then
      echo "make_reports.sh: $trial/model.pt not found: the sweep's seed-0 trial has not been trained on this machine" >&2
      exit 2
    fi
  done
done
for scenario in highway roundabout; do
  for variant in ann ssa ttsa; do
    cp "reports/sweep-$scenario/trials/$variant-s0/model.pt" "models/$variant-$scenario.pt"
  done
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
# Training curves of the shipped runs (the DQN baselines' folders hold no checkpoints: no density).
spikeprof curves reports/sweep-highway/trials/{ann,ssa,ttsa}-s0 reports/runs/dqn-4frame-highway-s0 \
  reports/runs/dqn-1frame-highway-s0 --out reports/training-highway --density-episodes 2 --seed 0
spikeprof curves reports/sweep-roundabout/trials/{ann,ssa,ttsa}-s0 --out reports/training-roundabout \
  --density-episodes 2 --seed 0
spikeprof check models/*.pt --baseline reports/baseline.json --write-baseline --episodes 3 --seed 0
