#!/usr/bin/env bash
# Every INTERVAL seconds (default 1200), copies the run's newly committed experts, references
# and training cells into docs/results/paper/store/ (keep.py) and commits that folder alone
# onto main, so a machine lost between two sessions costs at most INTERVAL of them
# (ten-seeds.md, "What a lost machine keeps"). Run it from the work tree, beside the study:
#
#   nohup docs/results/paper/keep-loop.sh ~/posekit-runs/paper5/store >> ~/posekit-runs/paper5/keep.log 2>&1 &
#
# A pass is skipped while the work tree is not on main or a merge, rebase, cherry-pick or
# bisect is under way; a commit that fails (another git command holds the index) unstages
# the folder again, so no later commit takes it in by accident.
set -uo pipefail
store="$(realpath -- "$1")"
cd "$(dirname "$0")/../../.."
kept=docs/results/paper/store
git_dir="$(git rev-parse --git-dir)"
while true; do
  sleep "${INTERVAL:-1200}"
  if [ "$(git symbolic-ref -q --short HEAD)" != main ] || [ -e "$git_dir/MERGE_HEAD" ] ||
     [ -e "$git_dir/CHERRY_PICK_HEAD" ] || [ -e "$git_dir/BISECT_LOG" ] ||
     [ -d "$git_dir/rebase-merge" ] || [ -d "$git_dir/rebase-apply" ]; then
    echo "== $(date -u +%FT%TZ) skipped: not on main, or a git operation is under way"
    continue
  fi
  . .venv/bin/activate
  echo "== $(date -u +%FT%TZ) $(python docs/results/paper/keep.py "$store" "$kept")"
  git add -- "$kept"
  if ! git diff --cached --quiet -- "$kept"; then
    git commit -q -m "results store: the 10-seed run's nodes committed by $(date -u +'%F %H:%M') UTC" -- "$kept" ||
      git reset -q -- "$kept"
  fi
done
