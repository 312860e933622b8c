#!/usr/bin/env bash
# Redraws the results figures from the committed progress tables and prints
# the per-run tables that docs/results.md quotes:
#   docs/img/results-<task>.png   all methods of a task, mean over seeds with min-max band
#   docs/img/results-push-shipped.png   push's shipped configuration only
# Usage: experiments/report.sh [task...]   (default: the four tasks of issue 6)
set -euo pipefail
cd "$(dirname "$0")/.."
qmp=${QMP:-target/release/qmp}
[ -x "$qmp" ] || cargo build --release
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(push pick-and-place pick-obstacle pick-and-throw)
for task in "${tasks[@]}"; do
  runs=()
  for d in docs/runs/"$task"-*; do
    [ -f "$d/progress.csv" ] && runs+=("$d")
  done
  [ ${#runs[@]} -gt 0 ] || { echo "## $task: no runs yet"; continue; }
  echo "## $task"
  "$qmp" plot "${runs[@]}" --out "docs/img/results-$task.png" --title "$task: test success (mean over seeds, band = min-max)"
  echo
  # Push's shipped configuration since 2026-12-15 (QMP-HER with uniform
  # replay, HER with energy replay) on its own plot.
  if [ "$task" = push ] && compgen -G "docs/runs/push-qmp-unif-s*" >/dev/null; then
    echo "## push, shipped configuration"
    "$qmp" plot docs/runs/push-qmp-unif-s* docs/runs/push-her-s* --out docs/img/results-push-shipped.png \
      --title "push, shipped configuration: success (mean, band = min-max)"
    echo
  fi
done
