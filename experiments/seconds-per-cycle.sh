#!/usr/bin/env bash
# Seconds per cycle, embedded and with separate processes (issue 6), for the
# given task and method; run it on an otherwise idle machine.
#   experiments/seconds-per-cycle.sh pick-obstacle qmp
# Embedded: `qmp bench learner --cycle-task TASK --cycle-method METHOD` times
# one full cycle (50 episodes, 1000 updates, 100 test episodes) after warm-up.
# Distributed: a learner, a primitive-server and one actor (4 environments)
# as processes on loopback train 2 cycles; the second cycle's `seconds`
# column of progress.csv is the figure (the first includes warm-up).
set -euo pipefail
cd "$(dirname "$0")/.."
task=${1:?task}; method=${2:?method}
qmp=${QMP:-target/release/qmp}
[ -x "$qmp" ] || cargo build --release -p qmp -p qmp-bench
"$qmp" bench learner --batch 256 --threads 2 --updates 1 --cycle-task "$task" --cycle-method "$method" | tail -1
dir=$(mktemp -d)
run="spc-$$"
"$qmp" learner "$task" --method "$method" --cycles 2 --out "$dir/run" --run "$run" \
  --listen tcp/127.0.0.1:17447 >"$dir/learner.out" 2>"$dir/learner.err" &
learner=$!
"$qmp" primitive-server --run "$run" --listen tcp/127.0.0.1:17448 --connect tcp/127.0.0.1:17447 2>"$dir/server.err" &
server=$!
sleep 1
"$qmp" actor --run "$run" --envs 4 --connect tcp/127.0.0.1:17447 --connect tcp/127.0.0.1:17448 >/dev/null 2>"$dir/actor.err" &
actor=$!
wait $learner
kill $server $actor 2>/dev/null || true
wait 2>/dev/null || true
seconds=$(tail -1 "$dir/run/progress.csv" | cut -d, -f8)
echo "{\"bench\":\"distributed-cycle\",\"task\":\"$task\",\"method\":\"$method\",\"actors\":1,\"envs\":4,\"cycle_seconds\":$seconds}"
rm -rf "$dir"
