#!/usr/bin/env bash
# The run as a Docker Swarm stack on a one-node swarm (deploy/stack.yaml):
# push trains with 3 actor replicas, and `docker service scale` to 4 adds an
# actor whose episodes the learner receives; then the secured variant
# (deploy/stack-secure.yaml, the certificates as Swarm secrets) trains, and
# sessions without the run's certificates hear nothing.
#
#   tests/swarm.sh            # needs the qmp:latest image (deploy/build.sh)
#
# A machine that is in no swarm is made a one-node swarm for the test and
# leaves it at the end; one already a swarm manager stays one (only the
# test's stacks, volumes and certificates are removed). Every wait is
# bounded. Ends with "N passed, M failed".
set -uo pipefail
cd "$(dirname "$0")/.."

qmp=${QMP_BIN:-${CARGO_TARGET_DIR:-target}/release/qmp}
[ -x "$qmp" ] || { echo "no $qmp: cargo build --release first" >&2; exit 1; }
docker image inspect "${QMP_IMAGE:-qmp:latest}" >/dev/null 2>&1 || { echo "no image: deploy/build.sh first" >&2; exit 1; }

joined=
case $(docker info --format '{{.Swarm.LocalNodeState}}') in
  inactive)
    docker swarm init --advertise-addr 127.0.0.1 >/dev/null || exit 1
    joined=1 ;;
  active)
    [ "$(docker info --format '{{.Swarm.ControlAvailable}}')" = true ] \
      || { echo "this node is a swarm worker: run the test on a manager" >&2; exit 1; } ;;
  *) echo "this node's swarm state is $(docker info --format '{{.Swarm.LocalNodeState}}'): try again later" >&2; exit 1 ;;
esac

S=qmps$$
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
port=$(free_port)
export QMP_ROUTER_PORT=$port QMP_TAP_PORT=$(free_port) QMP_RUN=sw$$ QMP_CYCLES=1000 QMP_ACTORS=3 QMP_ENVS=2
certs=$(mktemp -d)
# Removes a stack and waits for its containers to go (its network and
# volume go with them).
stack_rm() {
  docker stack rm "$1" >/dev/null 2>&1 || return 0
  local until=$((SECONDS + 60))
  while [ -n "$(docker ps -aq --filter "label=com.docker.stack.namespace=$1")" ] && [ $SECONDS -lt $until ]; do sleep 1; done
  until docker volume rm "$1_runs" >/dev/null 2>&1 || [ $SECONDS -ge $until ]; do
    docker volume inspect "$1_runs" >/dev/null 2>&1 || break
    sleep 1
  done
}
cleanup() {
  stack_rm "$S"
  stack_rm "${S}s"
  rm -rf "$certs"
  [ -z "$joined" ] || docker swarm leave --force >/dev/null 2>&1
}
trap cleanup EXIT

. tests/checks.sh
# Actors whose episodes the learner has received.
actors_heard() { learner | python3 -c '
import json, sys
got = json.load(sys.stdin).get("received_by_actor", {})
print(sum(1 for n in got.values() if n > 0))'; }
heard_at_least() { test "$(actors_heard)" -ge "$1"; }
running() { # service, replicas: that many of its tasks are running
  test "$(docker service ps "$1" --filter desired-state=running --format '{{.CurrentState}}' | grep -c '^Running')" -ge "$2"
}
deploy() { # stack, compose files...
  local stack=$1; shift
  local files=()
  for f in "$@"; do files+=(-c "$f"); done
  docker stack deploy --detach=true --resolve-image never "${files[@]}" "$stack" >/dev/null
}
say_tasks() { docker stack ps "$1" --no-trunc --format '{{.Name}} {{.CurrentState}} {{.Error}}' | head -20; }

echo "== docker stack deploy: push with 3 actor replicas (router on port $port)"
QMP_TASK=push deploy "$S" deploy/stack.yaml || { say_tasks "$S"; exit 1; }
check "the stack's 3 actors run" within 180 running "${S}_actor" 3
check "the learner receives episodes from 3 actors" within 240 heard_at_least 3 || say_tasks "$S"
check "push trains past cycle 1" within 400 cycle_above 0
node=$(docker info --format '{{.Name}}')
served() { metrics 40 | python3 -c '
import json, sys
rows = [json.loads(l) for l in sys.stdin if "\"role\":\"primitive-server\"" in l]
sys.exit(0 if any(r["id"] == sys.argv[1] and r.get("requests", 0) > 0 for r in rows) else 1)' "primitives-$node"; }
check "the node's primitive-server (site $node) answers the actors' queries" within 60 served

echo "== docker service scale to 4 actors"
docker service scale --detach "${S}_actor=4" >/dev/null
check "the fourth actor runs" within 120 running "${S}_actor" 4
check "the learner receives episodes from 4 actors" within 180 heard_at_least 4
before=$(cycle)
check "training goes on (past cycle $before)" within 300 cycle_above "$before"
stack_rm "$S"

echo "== the secured stack: mutual TLS over QUIC, the certificates as Swarm secrets"
QMP_CERTS_AT=/run/secrets deploy/certs.sh "$certs" >/dev/null
deploy/certs.sh "$certs" tap-host >/dev/null   # the host's tap: same authority, host paths
export QMP_CERTS=$certs QMP_RUN=sws$$ QMP_ACTORS=2
QMP_TASK=reach QMP_METHOD=her deploy "${S}s" deploy/stack.yaml deploy/stack-secure.yaml || { say_tasks "${S}s"; exit 1; }
tap_net=(--mode client --connect "quic/127.0.0.1:$port" --zenoh-config "$certs/tap-host.json5")
check "the secured stack trains past cycle 1, read over QUIC with a certificate" within 400 cycle_above 0 || say_tasks "${S}s"
check "the learner receives episodes from its 2 actors" within 120 heard_at_least 2
check "plain TCP to the secured router's port hears nothing" deaf --connect "tcp/127.0.0.1:$port"
deploy/certs.sh "$certs/other" tap >/dev/null   # another authority
check "a certificate of another authority hears nothing" deaf --connect "quic/127.0.0.1:$port" --zenoh-config "$certs/other/tap.json5"

summary
