#!/usr/bin/env bash
# What containers cost: env steps/s with 1, 2 and 4 actor replicas in
# containers (deploy/compose.yaml, actors running free) against the same
# roles with the same topology as plain processes on this machine (a
# router, every role its client, the tap too), in one run, alternating
# ROUNDS times; and the bytes of weights each actor receives per second at
# the paper's pace.
#
#   deploy/bench.sh [SECONDS [ROUNDS]]   # needs deploy/build.sh first; one JSON line per measurement
#
# With --secure it measures instead what the secured variant costs: env
# steps/s of the plain compose run against deploy/secure.yaml's (every role
# of the router's machine on its Unix socket with its role's password,
# mutual TLS over QUIC for what crosses machines, access control at the
# router), same replicas, alternating; and the candidate queries each
# missed (no answer in 200 ms).
#
#   deploy/bench.sh --secure [SECONDS [ROUNDS]]   # QMP_BENCH_ACTORS (default 2)
set -uo pipefail
cd "$(dirname "$0")/.."
secure=
[ "${1:-}" = --secure ] && { secure=1; shift; }
secs=${1:-15}
rounds=${2:-2}
qmp=${QMP_BIN:-${CARGO_TARGET_DIR:-target}/release/qmp}
if docker compose version >/dev/null 2>&1; then dc() { docker compose "$@"; }; else dc() { docker-compose "$@"; }; fi
P=qmpb$$
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
page=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
export QMP_TAP_PORT=$page QMP_ROUTER_PORT=$port QMP_RUN=bench$$ QMP_TASK=push QMP_CYCLES=1000 QMP_ENVS=4
A() { dc -p "$P" -f deploy/compose.yaml "$@"; }
S() { dc -p "$P" -f deploy/compose.yaml -f deploy/secure.yaml "$@"; }
procs=$(mktemp -d)
tap_net=(--mode client --connect "tcp/127.0.0.1:$port")
pids=()
# The same roles as plain processes: a router on $port, every role its client.
processes_up() { # actors
  local role
  rm -f "$procs/router.ready"
  ( export QMP_LISTEN=tcp/127.0.0.1:$port QMP_READY_FILE=$procs/router.ready; exec "$qmp" router ) >"$procs/router.log" 2>&1 &
  pids+=($!)
  # As compose does: every role starts once the router is ready.
  for _ in $(seq 100); do [ -f "$procs/router.ready" ] && break; sleep 0.1; done
  export QMP_MODE=client QMP_CONNECT=tcp/127.0.0.1:$port QMP_LOG=${QMP_LOG:-info,zenoh=error}
  QMP_OUT=$procs/run QMP_FREE_RUN=true "$qmp" learner >"$procs/learner.log" 2>&1 &
  pids+=($!)
  QMP_PRIMITIVES_DIR=primitives "$qmp" primitive-server >"$procs/primitive-server.log" 2>&1 &
  pids+=($!)
  for role in $(seq "$1"); do
    "$qmp" actor >"$procs/actor-$role.log" 2>&1 &
    pids+=($!)
  done
  "$qmp" tap --every 5 --http 127.0.0.1:0 >"$procs/tap.log" 2>&1 &
  pids+=($!)
  unset QMP_MODE QMP_CONNECT
}
processes_down() {
  [ ${#pids[@]} -gt 0 ] || return 0
  kill -TERM "${pids[@]}" 2>/dev/null
  wait "${pids[@]}" 2>/dev/null
  pids=()
  rm -rf "$procs/run"
}
trap 'processes_down; A down -v --remove-orphans -t 5 >/dev/null 2>&1; rm -rf "$procs"' EXIT

# The learner's metrics over `secs` seconds once warm-up is over, through the router's port.
window() {
  echo "$(date -u +%T) window: $*" >&2
  timeout $((secs + 180)) "$qmp" tap --json --run "$QMP_RUN" "${tap_net[@]}" 2>/dev/null |
    python3 -c '
import json, sys, time
secs, start, rows, missed, misses = float(sys.argv[1]), None, [], {}, {}
for line in sys.stdin:
    m = json.loads(line)
    if m.get("role") == "actor":                # steps acted without primitives, per actor
        missed[m.get("id")] = m.get("steps_without_primitives", 0)
        misses[m.get("id")] = m.get("candidate_misses", 0)
    if m.get("role") != "learner" or m.get("warmup", True):
        continue
    start = start or time.time() + 2            # two seconds for the rates to settle
    if time.time() >= start:
        rows.append(m)
    if start and time.time() >= start + secs:
        break
steps = [r["env_steps_per_s"] for r in rows]
print(json.dumps({"env_steps_per_s": round(sum(steps) / max(len(steps), 1)),
                  "updates_per_s": round(sum(r["updates_per_s"] for r in rows) / max(len(rows), 1), 1),
                  "weights_per_s": round(sum(r.get("weights_per_s", 0) for r in rows) / max(len(rows), 1), 2),
                  "weights_bytes": rows[-1].get("weights_bytes", 0) if rows else 0,
                  "steps_without_primitives": sum(missed.values()),
                  "candidate_misses": sum(misses.values())}))' "$secs"
}

if [ -n "$secure" ]; then
  certs=$procs/certs
  QMP_CERTS_AT=/certs deploy/certs.sh "$certs" >/dev/null
  deploy/certs.sh "$certs" tap-host >/dev/null
  export QMP_CERTS=$certs QMP_FREE_RUN=true
  for n in ${QMP_BENCH_ACTORS:-2}; do
    for round in $(seq "$rounds"); do
      QMP_ACTORS=$n A up -d >/dev/null 2>&1
      tap_net=(--mode client --connect "tcp/127.0.0.1:$port")
      p=$(window plain "$n")
      A down -v -t 5 >/dev/null 2>&1
      QMP_ACTORS=$n S up -d >/dev/null 2>&1
      tap_net=(--mode client --connect "quic/127.0.0.1:$port" --zenoh-config "$certs/tap-host.json5")
      s=$(window secured "$n")
      S down -v -t 5 >/dev/null 2>&1
      python3 -c '
import json, sys
n, r, p, s = int(sys.argv[1]), int(sys.argv[2]), json.loads(sys.argv[3]), json.loads(sys.argv[4])
cost = 1 - s["env_steps_per_s"] / max(p["env_steps_per_s"], 1)
print(json.dumps({"bench": "secure", "actors": n, "round": r,
                  "plain_env_steps_per_s": p["env_steps_per_s"],
                  "secured_env_steps_per_s": s["env_steps_per_s"], "secured_cost": round(cost, 3),
                  "candidate_misses": [p["candidate_misses"], s["candidate_misses"]],
                  "steps_without_primitives": [p["steps_without_primitives"], s["steps_without_primitives"]]}))' "$n" "$round" "$p" "$s"
    done
  done
  exit 0
fi

for n in ${QMP_BENCH_ACTORS:-1 2 4}; do
  for round in $(seq "$rounds"); do
    QMP_FREE_RUN=true QMP_ACTORS=$n A up -d >/dev/null 2>&1
    c=$(window containers "$n")
    A down -v -t 5 >/dev/null 2>&1
    processes_up "$n"
    p=$(window processes "$n")
    processes_down
    python3 -c '
import json, sys
n, r, c, p = int(sys.argv[1]), int(sys.argv[2]), json.loads(sys.argv[3]), json.loads(sys.argv[4])
cost = 1 - c["env_steps_per_s"] / max(p["env_steps_per_s"], 1)
print(json.dumps({"bench": "containers", "actors": n, "round": r,
                  "containers_env_steps_per_s": c["env_steps_per_s"],
                  "processes_env_steps_per_s": p["env_steps_per_s"], "containers_cost": round(cost, 3)}))' "$n" "$round" "$c" "$p"
  done
done

# The paper's pace (20 updates per episode): what weights cost each actor, and
# how many episodes per second one learner can take.
QMP_FREE_RUN= QMP_ACTORS=2 A up -d >/dev/null 2>&1
w=$(window weights)
python3 -c '
import json, sys
w = json.loads(sys.argv[1])
episodes_per_s = w["updates_per_s"] / 20
print(json.dumps({"bench": "weights", "actors": 2, "updates_per_s": w["updates_per_s"],
                  "weights_per_s": w["weights_per_s"], "weights_bytes": w["weights_bytes"],
                  "weights_bytes_per_s_per_actor": round(w["weights_per_s"] * w["weights_bytes"]),
                  "episodes_per_s_the_learner_takes": round(episodes_per_s, 2),
                  "env_steps_per_s_the_learner_takes": round(episodes_per_s * 50)}))' "$w"
