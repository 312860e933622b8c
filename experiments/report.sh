#!/usr/bin/env bash
# Redraws the results figures from the committed progress tables and prints
# the per-run tables that docs/results.md quotes:
#   docs/img/results-<task>.png   all methods of a task, mean over seeds with min-max band
#   docs/img/results-push-shipped.png   push's shipped configuration only
#   docs/img/results-mujoco-{push,pick-and-place,pick-obstacle}.png   (task `mujoco`) qmp's
#     learner in MuJoCo's Fetch (the mj-* runs) beside the same settings in
#     qmp's simulator
#   docs/img/results-td3-push.png   (task `td3`) TD3 beside DDPG on push
# Usage: experiments/report.sh [task...]   (default: the four tasks of issue 6)
set -euo pipefail
cd "$(dirname "$0")/.."
qmp=${QMP:-target/release/qmp}
[ -x "$qmp" ] || cargo build --release
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(push pick-and-place pick-obstacle pick-and-throw)
for task in "${tasks[@]}"; do
  if [ "$task" = mujoco ]; then
    echo "## MuJoCo's Fetch beside qmp's"
    "$qmp" plot docs/runs/mj-push-qmp-s* docs/runs/push-qmp-t1-s* docs/runs/mj-push-her-s0 \
      --out docs/img/results-mujoco-push.png --title "push: MuJoCo's FetchPush-v4 and qmp's (mean, band = min-max)"
    "$qmp" plot docs/runs/mj-pick-and-place-*-s[01] docs/runs/pick-and-place-her-s[01] \
      docs/runs/pick-and-place-qmp-amx-s[01] docs/runs/pick-and-place-*-cal-s[01] \
      docs/runs/pick-and-place-*-gain09-s[01] docs/runs/pick-and-place-*-floor-s[01] \
      --out docs/img/results-mujoco-pick-and-place.png \
      --title "pick-and-place: MuJoCo's FetchPickAndPlace-v4 and qmp's (mean, band = min-max)"
    "$qmp" plot docs/runs/mj-pick-obstacle-g-hgg-s* docs/runs/pick-obstacle-g-hgg-floor-s* \
      --out docs/img/results-mujoco-pick-obstacle.png \
      --title "G-HGG, PickObstacle: on MuJoCo's Fetch model and qmp's (mean, band = min-max)"
    echo
    continue
  fi
  if [ "$task" = td3 ]; then
    echo "## TD3 beside DDPG on push"
    "$qmp" plot docs/runs/push-ddpg-*-s[012] docs/runs/push-td3-*-s[012] --out docs/img/results-td3-push.png \
      --title "push: TD3 and DDPG, 3 seeds each (mean, band = min-max)"
    echo
    continue
  fi
  runs=()
  for d in docs/runs/"$task"-*; do
    [ -f "$d/progress.csv" ] && runs+=("$d")
  done
  [ ${#runs[@]} -gt 0 ] || { echo "## $task: no runs yet"; continue; }
  echo "## $task"
  "$qmp" plot "${runs[@]}" --out "docs/img/results-$task.png" --title "$task: test success (mean over seeds, band = min-max)"
  echo
  # Push's shipped configuration since 2026-12-15 (QMP-HER with uniform
  # replay, HER with energy replay) on its own plot: in the default physics
  # since 2026-12-25 (the -floor- runs, seeds 0-4; before the floor, the
  # -gain09- runs), in the calibrated one
  # (the -cal- runs) and in the original one (seeds 0-4).
  if [ "$task" = push ] && compgen -G "docs/runs/push-qmp-cal-s*" >/dev/null; then
    echo "## push, shipped configuration"
    "$qmp" plot docs/runs/push-qmp-floor-s* docs/runs/push-her-floor-s* \
      docs/runs/push-qmp-gain09-s* docs/runs/push-her-gain09-s* \
      docs/runs/push-qmp-cal-s* docs/runs/push-her-cal-s* docs/runs/push-qmp-unif-s[0-4] \
      docs/runs/push-her-s[0-2] --out docs/img/results-push-shipped.png \
      --title "push, shipped configuration: success (mean, band = min-max)"
    echo
  fi
done
