#!/usr/bin/env bash
# The probe designs compared on the same presses (docs/force.md, "Probes"):
#   1. data:  presses of every design (--probe all) on training seeds and on
#             development seeds, starts uniform in +-1.5 mm / +-3 deg (the
#             training set adds a quarter of near starts in +-0.5 mm);
#   2. table: per design, the network (vision labels), the linear and the kNN
#             fit on the training presses, one correction's residual on the
#             development presses against the truth;
#   3. curve: the chosen design's network against the number of training
#             episodes, on the presses of every design's file and, where there
#             is one, a file of that design alone (OUT/SOCKET_DESIGN_train.jsonl,
#             collected as in stage 1 with --probe DESIGN on other seeds).
#   bash scripts/force_probes.sh [STAGE: data|table|curve|all] [SOCKET] [OUT] [TRAIN_EPISODES] [DESIGN]
set -euo pipefail
cd "$(dirname "$0")/.."
stage=${1:-all}
socket=${2:-hdmi}
out=${3:-out/force_probes}
n_train=${4:-8}
design=${5:-corner}
vfi=.venv/bin/vfi
train="$out/${socket}_all_train.jsonl"
dev="$out/${socket}_all_dev.jsonl"
more="$out/${socket}_${design}_train.jsonl"
[ -f "$more" ] || more=""
if [ "$stage" = data ] || [ "$stage" = all ]; then
  $vfi collect force --socket "$socket" --probe all --episodes "$n_train" --presses 30 --seed 100 --max-yaw-deg 3 \
    --near-frac 0.25 --near-mm 0.5 --out "$train" | tail -n 1 &
  $vfi collect force --socket "$socket" --probe all --episodes 4 --presses 30 --seed 4000 --max-yaw-deg 3 \
    --out "$dev" | tail -n 1 &
  wait
fi
if [ "$stage" = table ] || [ "$stage" = all ]; then
  for d in straight tilted corner all; do
    $vfi train force --probe "$d" --data "$train" --out "$out/${socket}_$d.pt" > /dev/null
    $vfi eval force --checkpoint "$out/${socket}_$d.pt" --data "$dev" --train-data "$train" --out "$out/eval_${socket}_$d" > /dev/null
  done
  .venv/bin/python scripts/force_probe_table.py "$out"/eval_"${socket}"_*/eval.json
fi
if [ "$stage" = curve ] || [ "$stage" = all ]; then
  # shellcheck disable=SC2086  # $more is one path or nothing
  episodes=$(cat "$train" $more | .venv/bin/python -c "import json, sys; print(len({json.loads(l).get('episode') for l in sys.stdin}))")
  prev=0
  for n in 2 4 8 16 32; do
    # Once a point takes every episode, a larger one would train the same network again.
    [ "$prev" -lt "$episodes" ] || break
    prev=$n
    $vfi train force --probe "$design" --max-episodes "$n" --data "$train" $more --out "$out/curve_${socket}_$n.pt" > /dev/null
    $vfi eval force --checkpoint "$out/curve_${socket}_$n.pt" --data "$dev" --out "$out/eval_curve_${socket}_$n" > /dev/null
  done
  .venv/bin/python scripts/force_probe_table.py "$out"/eval_curve_"${socket}"_*/eval.json
fi
