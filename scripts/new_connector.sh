#!/usr/bin/env bash
# A new connector type end to end, as docs/new_connector.md describes it: the
# detector's data and training (the shipped types and the new one), the stereo
# calibration with the new type's per-rim zeros, vision-labelled presses and
# the force network, then a vision-force trial of the new type. Nothing in the
# repository is written: the models go to OUT/models (read back with
# --models), the calibration to OUT/calib (--calib-dir), each step's seconds
# to OUT/times.tsv.
#   bash scripts/new_connector.sh SPECS TYPE OUT [full|small]
# SPECS holds TYPE.toml (docs/connectors.md). small is the least that runs
# every step (CI): its models are not trained to be used.
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: bash scripts/new_connector.sh SPECS TYPE OUT [full|small]" >&2; exit 2; }
specs=$(cd "$1" && pwd)
type=$2
mkdir -p "$3"
out=$(cd "$3" && pwd)
size=${4:-full}
root=$(cd "$(dirname "$0")/.." && pwd)
vfi=${VFI:-$root/.venv/bin/vfi}
case $size in
  full) images=200 iters=3600 zeros=() grid=5 acq=3 zero_eps=20 force_eps=14 presses=30 trials=10 ;;
  small) images=10 iters=20 zeros=(--offset-types "$type") grid=2 acq=1 zero_eps=1 force_eps=2 presses=3 trials=1 ;;
  *) echo "size $size: full or small" >&2; exit 2 ;;
esac
with=(--connectors "$specs")
: > "$out/times.tsv"
step() {
  local name=$1 t0=$SECONDS
  shift
  "$vfi" "$@" "${with[@]}" | tail -n 1
  printf '%s\t%s\n' "$name" $((SECONDS - t0)) >> "$out/times.tsv"
}
mkdir -p "$out/models" "$out/calib"
step "detector data" dataset detector --n "$images" --seed 0 --out "$out/detector_data"
step "detector training" train detector --data "$out/detector_data" --out "$out/models/detector.pt" --iters "$iters"
# The wrist camera's calibration does not depend on the connector types.
cp "$root/calibration/data/wrist.json" "$root/calibration/data/wrist_intrinsics.json" "$out/calib/"
step "stereo calibration" calibrate stereo "${zeros[@]}" --grid "$grid" --acquisitions "$acq" \
  --offset-episodes "$zero_eps" --out "$out/calib"
step "force data" collect force --socket "$type" --episodes "$force_eps" --presses "$presses" --seed 0 \
  --near-frac 0.5 --calib-dir "$out/calib" --out "$out/force_$type.jsonl"
step "force network" train force --data "$out/force_$type.jsonl" --out "$out/models/force_$type.pt"
step "trial" trial --policy vision-force --socket "$type" --episodes "$trials" --seed 1000 --calib-dir "$out/calib" \
  --models "$out/models" --out "$out/trial.jsonl"
