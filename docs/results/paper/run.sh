#!/usr/bin/env bash
# Runs the paper study from the clone this script lives in (see docs/results/paper/README.md).
# Walker2d-v5 first (the main experiment), then Hopper-v5, then Humanoid-v5, into one store;
# then the whole `paper` profile, which finds every node cached, and its report.
# Rerunning this script resumes from the store's checkpoints (same clone, same store).
#
#   cd ~/posekit-runs/paper && WORKERS=1 nohup docs/results/paper/run.sh >> run.log 2>&1 &
#
# RUN_DIR (default: the clone's parent folder) holds store/, prefect/ and report/.
set -euo pipefail
here="$(cd "$(dirname "$0")/../../.." && pwd)"
RUN_DIR="${RUN_DIR:-$(dirname "$here")}"
WORKERS="${WORKERS:-1}"
export PREFECT_HOME="$RUN_DIR/prefect"
export PREFECT_SERVER_ANALYTICS_ENABLED=false
export MUJOCO_GL="${MUJOCO_GL:-egl}"
. "$here/.venv/bin/activate"
cd "$here"
store="$RUN_DIR/store"
echo "== $(date -u +%FT%TZ) commit $(git rev-parse HEAD) workers $WORKERS store $store"
for part in walker2d hopper humanoid; do
  echo "== $(date -u +%FT%TZ) start $part"
  /usr/bin/time -v posekit run docs/results/paper/configs/$part.yaml --store "$store" --workers "$WORKERS"
  echo "== $(date -u +%FT%TZ) done $part"
done
echo "== $(date -u +%FT%TZ) start paper"
/usr/bin/time -v posekit run --profile paper --store "$store" --workers "$WORKERS"
posekit report --profile paper --store "$store" --out "$RUN_DIR/report"
echo "== $(date -u +%FT%TZ) done paper; report in $RUN_DIR/report"
