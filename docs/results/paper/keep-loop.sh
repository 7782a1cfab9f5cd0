#!/usr/bin/env bash
# Every INTERVAL seconds (default 1200), copies the run's newly committed experts, references
# and training cells into docs/results/paper/store/ (keep.py) and commits that folder alone,
# so a machine lost between two sessions costs at most INTERVAL of them (ten-seeds.md, "What
# a lost machine keeps"). Run it from the work tree, beside the study:
#
#   nohup docs/results/paper/keep-loop.sh ~/posekit-runs/paper5/store >> ~/posekit-runs/paper5/keep.log 2>&1 &
set -uo pipefail
cd "$(dirname "$0")/../../.."
store="$1"
kept=docs/results/paper/store
while true; do
  sleep "${INTERVAL:-1200}"
  . .venv/bin/activate
  echo "== $(date -u +%FT%TZ) $(python docs/results/paper/keep.py "$store" "$kept")"
  git add -- "$kept"
  if ! git diff --cached --quiet -- "$kept"; then
    git commit -q -m "results store: the 10-seed run's nodes committed by $(date -u +'%F %H:%M') UTC" -- "$kept"
  fi
done
