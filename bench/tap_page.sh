#!/usr/bin/env bash
# What the tap's live page costs: the tap's CPU (share of one core) while
# separate processes train push (learner, primitive-server, 2 actors), first
# with no page open, then with the page open in headless chromium for the
# same time. The tap only subscribes (and asks the learner for new cycles).
#
#   bench/tap_page.sh [SECONDS]     # needs `cargo build --release` and chromium; prints JSON lines
set -uo pipefail
cd "$(dirname "$0")/.."
secs=${1:-60}
qmp=${QMP_BIN:-${CARGO_TARGET_DIR:-target}/release/qmp}
[ -x "$qmp" ] || { echo "no $qmp: cargo build --release first" >&2; exit 1; }
browser=$(command -v chromium || command -v chromium-browser) || { echo "no chromium: apt-get install chromium" >&2; exit 1; }
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
dir=$(mktemp -d)
pids=()
trap 'kill -TERM "${pids[@]}" 2>/dev/null; wait 2>/dev/null; rm -rf "$dir"' EXIT

export QMP_RUN=tapbench$$ QMP_LOG=${QMP_LOG:-info,zenoh=error}
learner=tcp/127.0.0.1:$(free_port) server=tcp/127.0.0.1:$(free_port) http=127.0.0.1:$(free_port)
"$qmp" learner push --cycles 1000 --out "$dir/run" --listen "$learner" >"$dir/learner.log" 2>&1 &
pids+=($!)
"$qmp" primitive-server --listen "$server" --connect "$learner" >"$dir/server.log" 2>&1 &
pids+=($!)
for a in 1 2; do
  "$qmp" actor --id "a$a" --connect "$learner" --connect "$server" >"$dir/a$a.log" 2>&1 &
  pids+=($!)
done
"$qmp" tap --every 60 --http "$http" --connect "$learner" --connect "$server" >"$dir/tap.log" 2>&1 &
tap=$!
pids+=($tap)

# CPU seconds (user + system) of a process.
cpu() { awk -v hz="$(getconf CLK_TCK)" '{print ($14 + $15) / hz}' "/proc/$1/stat"; }
share() { python3 -c "import sys; print(round((float(sys.argv[2]) - float(sys.argv[1])) / float(sys.argv[3]), 4))" "$@"; }

# Past warm-up, so the run is training and the tap has every role's metrics.
for _ in $(seq 120); do grep -q 'warm-up done\|cycle done' "$dir/learner.log" && break; sleep 1; done
sleep 5

c0=$(cpu "$tap")
sleep "$secs"
c1=$(cpu "$tap")
echo "{\"bench\": \"tap\", \"page_open\": false, \"seconds\": $secs, \"tap_cpu_of_one_core\": $(share "$c0" "$c1" "$secs")}"

"$browser" --headless --no-sandbox --disable-gpu --disable-dev-shm-usage --no-first-run \
  --remote-debugging-port=0 "http://$http/?run=$QMP_RUN" >"$dir/browser.log" 2>&1 &
browser_pid=$!
pids+=($browser_pid)
sleep 5
c0=$(cpu "$tap")
sleep "$secs"
c1=$(cpu "$tap")
requests=$(curl -fsS "http://$http/state?run=$QMP_RUN" | python3 -c 'import json,sys; s=json.load(sys.stdin); print(s["points"], len(s["actors"]))')
echo "{\"bench\": \"tap\", \"page_open\": true, \"seconds\": $secs, \"tap_cpu_of_one_core\": $(share "$c0" "$c1" "$secs"), \"cycles_on_page_and_actors\": \"$requests\"}"
