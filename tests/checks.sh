# Shared by the container tests (tests/containers.sh, tests/swarm.sh), sourced
# after they set `qmp` (the CLI), `port` (the router's published port) and
# QMP_RUN: numbered checks, bounded waits, and the run's metrics read
# through the router's port with `qmp tap`, as any tool elsewhere would.
# `tap_net` holds the tap's network flags; the secured parts set their own.

passed=0 failed=0
check() { # name, then a command that must succeed
  local name=$1; shift
  if "$@"; then echo "ok - $name"; passed=$((passed + 1)); else echo "not ok - $name"; failed=$((failed + 1)); fi
}
# Runs "$2..." every 2 s until it succeeds or $1 seconds pass.
within() {
  local until=$((SECONDS + $1)); shift
  until "$@"; do [ $SECONDS -lt "$until" ] || return 1; sleep 2; done
}
# The run's metrics for a few seconds, one JSON object a line.
tap_net=(--mode client --connect "tcp/127.0.0.1:$port")
metrics() {
  timeout 20 "$qmp" tap --json --count "${1:-30}" --run "$QMP_RUN" "${tap_net[@]}" 2>/dev/null
}
# The learner's latest metrics ({} before the first).
learner() { metrics 40 | python3 -c '
import json, sys
rows = [json.loads(l) for l in sys.stdin if "\"role\":\"learner\"" in l]
print(json.dumps(rows[-1]) if rows else "{}")'; }
field() { python3 -c "import json,sys; v=json.load(sys.stdin); print(v.get('$1', 0))"; }
cycle() { learner | field cycle; }
cycle_above() { test "$(cycle)" -gt "$1"; }
# A session without the run's certificate hears nothing of it (its network
# flags follow).
deaf() {
  local heard
  heard=$(timeout 15 "$qmp" tap --json --count 1 --run "$QMP_RUN" --mode client "$@" 2>/dev/null)
  [ -z "$heard" ]
}
# The last line: "N passed, M failed", and the exit status.
summary() {
  echo "$passed passed, $failed failed"
  [ "$failed" = 0 ]
}
