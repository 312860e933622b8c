#!/usr/bin/env bash
# Reproduces the runs of issue 6 (the paper's four experiments) from scratch,
# or continues them: each run lives in runs/NAME (not committed) and resumes
# from its last checkpoint when one exists, so the script can be stopped and
# restarted at any point. After each run, its progress.csv, config.toml,
# commands.txt and run.json are copied to docs/runs/NAME/ (committed).
#
#   experiments/run.sh NAME...      runs from experiments/plan.txt
#   experiments/run.sh all          every run in the plan, in order
#   experiments/run.sh list         prints the plan with each run's progress
set -euo pipefail
cd "$(dirname "$0")/.."
plan=experiments/plan.txt
qmp=${QMP:-target/release/qmp}
[ -x "$qmp" ] || cargo build --release
# Runs whose task is a Gymnasium id (FetchPush-v4, qmp/FetchPush-v0) train
# from Python (experiments/train_gym.py), with the same arguments.
python=${QMP_PYTHON:-python3}
trainer() { # task: the command that trains it
  case "$1" in
    *-v[0-9]*) echo "$python experiments/train_gym.py" ;;
    *) echo "$qmp train" ;;
  esac
}

lines() { grep -v '^\s*#' "$plan" | grep -v '^\s*$'; }

if [ "${1:-}" = "list" ]; then
  lines | while read -r name task method seed cycles _; do
    done_=$(tail -n +2 "runs/$name/progress.csv" 2>/dev/null | wc -l || true)
    printf '%-30s %-15s %-11s seed %s  %3s/%s cycles\n' "$name" "$task" "$method" "$seed" "$done_" "$cycles"
  done
  exit 0
fi
[ $# -gt 0 ] || { sed -n '2,12p' "$0"; exit 2; }
names=("$@")
[ "$1" = "all" ] && mapfile -t names < <(lines | awk '{print $1}')

for want in "${names[@]}"; do
  line=$(lines | awk -v n="$want" '$1 == n') || true
  [ -n "$line" ] || { echo "no run named $want in $plan" >&2; exit 2; }
  read -r name task method seed cycles extra <<<"$line"
  if [ "$method" = sb3-ddpg ]; then
    # Stable-Baselines3's DDPG + HER, the peer of qmp's HER (its own trainer,
    # checkpoint and record: experiments/sb3_ddpg_her.py).
    stop=$(grep -oE -- '--stop-at [0-9.]+' <<<"$extra" || true)
    if [ -d "runs/$name/checkpoint" ]; then
      # shellcheck disable=SC2086 # stop is empty or `--stop-at S`
      $python experiments/sb3_ddpg_her.py --resume "runs/$name" --cycles "$cycles" $stop
    else
      # shellcheck disable=SC2086
      $python experiments/sb3_ddpg_her.py "$task" --seed "$seed" --cycles "$cycles" --out "runs/$name" $stop
    fi
    mkdir -p "docs/runs/$name"
    cp "runs/$name/progress.csv" "runs/$name/commands.txt" "runs/$name/run.json" "docs/runs/$name/"
    continue
  fi
  if [ -f "runs/$name/checkpoint.bin" ]; then
    # The run keeps its configuration; only --stop-at is an argument of the call.
    stop=$(grep -oE -- '--stop-at [0-9.]+' <<<"$extra" || true)
    # shellcheck disable=SC2086 # stop is empty or `--stop-at S`
    $(trainer "$task") --resume "runs/$name" --cycles "$cycles" $stop
  else
    # shellcheck disable=SC2086 # extra holds further `--set key=value` arguments
    $(trainer "$task") "$task" --method "$method" --seed "$seed" --cycles "$cycles" --out "runs/$name" $extra
  fi
  mkdir -p "docs/runs/$name"
  cp "runs/$name/progress.csv" "runs/$name/config.toml" "runs/$name/commands.txt" "docs/runs/$name/"
  # A binary that writes no run record of its own: rebuild it from the
  # tables, as for the runs made before records existed.
  if [ -f "runs/$name/run.json" ]; then
    cp "runs/$name/run.json" "docs/runs/$name/"
  else
    python3 lab/scripts/write_run_records.py "docs/runs/$name"
  fi
done
