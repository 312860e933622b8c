#!/usr/bin/env bash
# The deployment against real containers (deploy/compose.yaml, deploy/actors.yaml):
# training across containers, an actor killed, the learner killed and
# restarted, an actor cut off the network for 10 s, actors of a second
# project that reach only the router's published port, stop and up again;
# then the secured variant (deploy/secure.yaml): it trains, and a session
# without the run's certificates hears nothing through its published port.
#
#   tests/containers.sh            # needs the qmp:latest image (deploy/build.sh)
#
# Everything it starts is its own (project names with this shell's PID) and
# is removed on exit; every wait is bounded. Ends with "N passed, M failed".
set -uo pipefail
cd "$(dirname "$0")/.."

qmp=${QMP_BIN:-${CARGO_TARGET_DIR:-target}/release/qmp}
[ -x "$qmp" ] || { echo "no $qmp: cargo build --release first" >&2; exit 1; }
docker image inspect "${QMP_IMAGE:-qmp:latest}" >/dev/null 2>&1 || { echo "no image: deploy/build.sh first" >&2; exit 1; }

if docker compose version >/dev/null 2>&1; then dc() { docker compose "$@"; }; else dc() { docker-compose "$@"; }; fi
P=qmpt$$
X=qmpx$$
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
page=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
export QMP_TAP_PORT=$page QMP_ROUTER_PORT=$port QMP_RUN=ci$$ QMP_TASK=reach QMP_METHOD=her QMP_CYCLES=1000 QMP_ACTORS=3 QMP_ENVS=2
A() { dc -p "$P" -f deploy/compose.yaml "$@"; }
B() { QMP_CONNECT=tcp/host.docker.internal:$port QMP_ACTORS=1 dc -p "$X" -f deploy/actors.yaml "$@"; }
out=/runs/reach-$QMP_RUN-s0

S() { dc -p "$P"s -f deploy/compose.yaml -f deploy/secure.yaml "$@"; }
certs=$(mktemp -d)
cleanup() {
  B down -v --remove-orphans -t 5 >/dev/null 2>&1
  A down -v --remove-orphans -t 5 >/dev/null 2>&1
  S down -v --remove-orphans -t 5 >/dev/null 2>&1
  rm -rf "$certs"
}
trap cleanup EXIT

. tests/checks.sh
actors_seen() { metrics 60 | python3 -c '
import json, sys
print(len({json.loads(l)["id"] for l in sys.stdin if "\"role\":\"actor\"" in l}))'; }
container() { A ps -q "$1" | sed -n "${2:-1}p"; }
actors_at_least() { test "$(actors_seen)" -ge "$1"; }
# (Output is captured before grep: with pipefail, `grep -q` closing the pipe
# early would fail the producer.)
logs_say() { local log; log=$(docker logs --since "$2" "$1" 2>&1); grep -q "$3" <<<"$log"; }
now() { date -u +%Y-%m-%dT%H:%M:%S; }
progress() { A exec -T learner cat "$out/progress.csv" 2>/dev/null || A run --rm -T --no-deps --entrypoint cat learner "$out/progress.csv"; }
cycles_continuous() { progress | python3 -c '
import sys
c = [int(l.split(",")[0]) for l in sys.stdin.read().split()[1:]]
sys.exit(0 if c and c == list(range(1, len(c) + 1)) else 1)'; }

echo "== compose up: reach with 3 actor replicas (router on port $port)"
A up -d >/dev/null 2>&1 || { A logs --tail 50; exit 1; }
check "the tap sees 3 distinct actors" within 120 actors_at_least 3
check "training passes cycle 1" within 300 cycle_above 0
page_lists_run() { local runs; runs=$(curl -fsS "http://127.0.0.1:$page/runs" 2>/dev/null) && grep -q "\"run\":\"$QMP_RUN\"" <<<"$runs"; }
check "the tap's page (published port $page) lists the run" within 60 page_lists_run

echo "== a second actor with a live actor's id is refused"
taken=$(metrics 30 | python3 -c '
import json, sys
ids = [json.loads(l)["id"] for l in sys.stdin if "\"role\":\"actor\"" in l]
print(ids[0] if ids else "none")')
refused() {
  local said; said=$(A run --rm -T --no-deps actor actor --id "$taken" 2>&1)
  grep -q "another actor with id \`$taken\` is alive" <<<"$said"
}
check "a duplicate actor id ($taken) is refused with a clear message" refused

echo "== kill an actor"
victim=$(container actor 1)
t=$(now)
docker kill "$victim" >/dev/null
# Its replacement: compose brings the service back to its replicas.
A up -d --no-recreate >/dev/null 2>&1
fresh_weights() { # the restarted actor's first weights came within 1 s of its start
  logs_say "$victim" "$t" "acting with the learner's weights" || return 1
  metrics 40 | python3 -c '
import json, sys
host = sys.argv[1][:12]
rows = [json.loads(l) for l in sys.stdin if "\"role\":\"actor\"" in l and host in l]
sys.exit(0 if rows and 0 < rows[-1]["first_weights_s"] <= 1.0 else 1)' "$victim"
}
check "the killed actor's replacement has weights within 1 s" within 60 fresh_weights
before=$(cycle)
check "training goes on after the kill" within 300 cycle_above "$before"

echo "== kill the learner and start it again"
t=$(now)
docker kill "$(container learner)" >/dev/null
A up -d --no-recreate >/dev/null 2>&1   # started again, it continues the run in the volume
check "the restarted learner continues the run" within 120 logs_say "$(container learner)" "$t" "holds a run: continuing"
before=$(cycle)
check "cycles go on after the restart" within 300 cycle_above "$before"
check "cycle numbers continue without gaps" cycles_continuous

echo "== cut an actor off the network for 10 s"
cut=$(container actor 2)
net=$(docker inspect -f '{{range $k, $v := .NetworkSettings.Networks}}{{$k}} {{end}}' "$cut" | awk '{print $1}')
of_cut() { # the cut-off actor's latest metrics field $1
  metrics 40 | python3 -c '
import json, sys
rows = [json.loads(l) for l in sys.stdin if "\"role\":\"actor\"" in l and sys.argv[1][:12] in l]
print(rows[-1][sys.argv[2]] if rows else 0)' "$cut" "$1"; }
accounted_at_learner() { # received + lost of the cut-off actor at the learner
  learner | python3 -c '
import json, sys
m, host = json.load(sys.stdin), sys.argv[1][:12]
ids = [k for k in m.get("received_by_actor", {}) if host in k]
print(sum(m["received_by_actor"][k] + m.get("lost_episodes", {}).get(k, 0) for k in ids))' "$cut"; }
r0=$(accounted_at_learner)   # before p0: r - r0 covers every episode since p0 too
p0=$(of_cut published)
docker network disconnect "$net" "$cut"
sleep 10
docker network connect "$net" "$cut"
s0=$(of_cut env_steps)
steps_above() { test "$(of_cut env_steps)" -gt "$1"; }
check "the cut-off actor rejoins by itself" within 90 steps_above "$s0"
p1=$(of_cut published)
covers() { # the learner accounts for every episode published across the cut
  local r; r=$(accounted_at_learner)
  echo "  published $p0 -> $p1, received + lost at the learner $r0 -> $r" >&2
  [ $((r - r0)) -ge $((p1 - p0)) ] && [ "$p1" -gt "$p0" ]
}
check "every episode the cut-off actor published is received or counted lost" within 60 covers

echo "== actors of a second project, reaching only the router's published port"
B up -d >/dev/null 2>&1
other=$(B ps -q actor | head -c 12)
check "the other machine's actor started" test -n "$other"
contributed() { learner | python3 -c '
import json, sys
got = json.load(sys.stdin).get("received_by_actor", {})
sys.exit(0 if any(sys.argv[1] in k and n > 0 for k, n in got.items()) else 1)' "$other"; }
check "the other machine's actor contributes episodes" within 120 contributed

echo "== stop, then up: the run continues"
A stop -t 20 >/dev/null 2>&1
code=$(docker inspect -f '{{.State.ExitCode}}' "$(container learner)")
check "the learner stopped cleanly on SIGTERM (exit $code)" test "$code" = 0
before=$(progress | tail -n 1 | cut -d, -f1)
A up -d >/dev/null 2>&1
check "after up the learner continues after cycle $before" within 300 cycle_above "$before"

echo "== the run completes: its learner, recreated with QMP_CYCLES two cycles on, continues and ends the run"
# (The run is long enough for every failure above; here it is given an end.)
end=$(( $(cycle) + ${QMP_TEST_EXTRA_CYCLES:-2} ))
QMP_CYCLES=$end A up -d --no-deps learner >/dev/null 2>&1
finished() { [ "$(docker inspect -f '{{.State.Status}}' "$(container learner)")" = exited ]; }
within 900 finished
summary=$(docker logs "$(container learner)" 2>/dev/null | grep '^{' | tail -n 1)
echo "learner: $summary"
check "reach reaches 0.9 test success" python3 -c '
import json, sys
sys.exit(0 if json.loads(sys.argv[1])["success_rate"] >= 0.9 else 1)' "$summary"
check "cycle numbers continue without gaps to the end" cycles_continuous

echo "== the secured variant: mutual TLS over QUIC and access control (deploy/secure.yaml)"
A down -v -t 5 >/dev/null 2>&1
QMP_CERTS_AT=/certs deploy/certs.sh "$certs" >/dev/null
deploy/certs.sh "$certs" tap-host >/dev/null   # the host's tap: same authority, host paths
export QMP_CERTS=$certs QMP_RUN=sec$$ QMP_CYCLES=1000 QMP_ACTORS=2
S up -d >/dev/null 2>&1 || { S logs --tail 50; exit 1; }
tap_net=(--mode client --connect "quic/127.0.0.1:$port" --zenoh-config "$certs/tap-host.json5")
check "the secured run trains past cycle 1, read over QUIC with a certificate" within 300 cycle_above 0
check "the secured run has its 2 actors" within 60 actors_at_least 2
check "plain TCP to the secured router's port hears nothing" deaf --connect "tcp/127.0.0.1:$port"
deploy/certs.sh "$certs/other" tap >/dev/null   # another authority
check "a certificate of another authority hears nothing" deaf --connect "quic/127.0.0.1:$port" --zenoh-config "$certs/other/tap.json5"
before=$(cycle)
check "the secured run goes on (past cycle $before)" within 120 cycle_above "$before"
secured_log_clean() { ! S logs learner 2>&1 | grep -q "refused a message"; }
check "the secured learner refused nothing" secured_log_clean

summary
