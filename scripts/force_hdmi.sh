#!/usr/bin/env bash
# The force stage on HDMI, as docs/force.md and docs/results.md report it:
#   1. vision-labelled presses on training seeds, the network (shipped as
#      checkpoints/force_hdmi.pt) and its truth-labelled ablation;
#   2. held-out presses on test seeds and the network on them beside the
#      linear and kNN fits;
#   3. the force policies on the headline's HDMI test episodes (paired with
#      scripts/headline.sh's files in the same directory).
#   bash scripts/force_hdmi.sh [STAGE: data|eval|trials|all] [OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
stage=${1:-all}
out=${2:-out/force}
runs=${3:-out/headline}
vfi=.venv/bin/vfi
if [ "$stage" = data ] || [ "$stage" = all ]; then
  $vfi collect force --socket hdmi --episodes 40 --presses 30 --seed 0 --near-frac 0.5 --out "$out/hdmi_train.jsonl" | tail -n 1
  $vfi train force --data "$out/hdmi_train.jsonl" --out checkpoints/force_hdmi.pt | tail -n 1
  $vfi train force --data "$out/hdmi_train.jsonl" --labels truth --out "$out/force_hdmi_truth.pt" | tail -n 1
fi
if [ "$stage" = eval ] || [ "$stage" = all ]; then
  $vfi collect force --socket hdmi --episodes 6 --presses 30 --seed 200000 --max-yaw-deg 2 --out "$out/hdmi_test.jsonl" | tail -n 1
  $vfi eval force --checkpoint checkpoints/force_hdmi.pt --data "$out/hdmi_test.jsonl" --train-data "$out/hdmi_train.jsonl" --trials 40 --out "$out/eval_vision" | tail -n 1
  $vfi eval force --checkpoint "$out/force_hdmi_truth.pt" --data "$out/hdmi_test.jsonl" --out "$out/eval_truth" | tail -n 1
fi
if [ "$stage" = trials ] || [ "$stage" = all ]; then
  for p in vision-force spiral; do
    $vfi trial --policy "$p" --socket hdmi --episodes 50 --seed 200000 --out "$runs/${p}_hdmi.jsonl" > /dev/null &
  done
  wait
fi
