#!/usr/bin/env bash
# The README's headline table: every policy on every socket type, default cell
# (panels tilted up to +-10 deg), shipped calibration and checkpoints, on the
# declared test seeds (vfi/seeds.py: TEST starts at 200000), paired (the same
# seeds for every policy). Two streams, one per core; re-running resumes.
#   bash scripts/headline.sh [EPISODES] [OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-50}
out=${2:-out/headline}
vfi=.venv/bin/vfi
stream() {
  for p in "$@"; do
    for t in rj45 hdmi usb-a; do
      f="$out/${p}_${t}.jsonl"
      # A complete file (of any code version) is kept; an incomplete one resumes.
      if [ -f "$f" ] && [ "$(wc -l < "$f")" -ge "$n" ]; then continue; fi
      $vfi trial --policy "$p" --socket "$t" --episodes "$n" --seed 200000 --out "$f" > /dev/null || echo "failed: $f" >&2
    done
  done
}
stream vision-approach oracle &
stream vision-only blind &
wait
$vfi report "$out" --out "$out/report" | tail -n 1
