#!/usr/bin/env bash
# Runs parts of the paper study from the clone this script lives in, into one store
# (see docs/results/paper/ten-seeds.md, "How it runs"). Each argument is a part: walker2d,
# hopper or humanoid (docs/results/paper/configs/PART.yaml, the paper profile's nodes of one
# env), or paper (the whole profile, which then finds every node but the report cached, and
# its report). Two processes run parts side by side, each on one worker, with a Prefect home
# of its own:
#
#   cd ~/posekit-runs/paper && nohup posekit/docs/results/paper/run.sh humanoid >> run-humanoid.log 2>&1 &
#   cd ~/posekit-runs/paper && nohup posekit/docs/results/paper/run.sh walker2d hopper >> run.log 2>&1 &
#   # once both have finished:
#   cd ~/posekit-runs/paper && posekit/docs/results/paper/run.sh paper >> run.log 2>&1
#
# Running the same command again resumes from the store's checkpoints (same clone, same store).
# RUN_DIR (default: the clone's parent folder) holds store/, prefect-PART/ and report/.
set -euo pipefail
here="$(cd "$(dirname "$0")/../../.." && pwd)"
RUN_DIR="${RUN_DIR:-$(dirname "$here")}"
WORKERS="${WORKERS:-1}"
export PREFECT_SERVER_ANALYTICS_ENABLED=false
export MUJOCO_GL="${MUJOCO_GL:-egl}"
. "$here/.venv/bin/activate"
cd "$here"
store="$RUN_DIR/store"
for part in "$@"; do
  export PREFECT_HOME="$RUN_DIR/prefect-$part"
  echo "== $(date -u +%FT%TZ) commit $(git rev-parse HEAD) workers $WORKERS store $store: start $part"
  if [ "$part" = paper ]; then
    /usr/bin/time -v posekit run --profile paper --store "$store" --workers "$WORKERS"
    posekit report --profile paper --store "$store" --out "$RUN_DIR/report"
  else
    /usr/bin/time -v posekit run "docs/results/paper/configs/$part.yaml" --store "$store" --workers "$WORKERS"
  fi
  echo "== $(date -u +%FT%TZ) done $part"
done
