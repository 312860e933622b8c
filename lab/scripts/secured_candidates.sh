#!/usr/bin/env bash
# Candidate-query misses and env steps over plain TCP against the secured
# link (mutual TLS over QUIC), on loopback, processes: router, free-running
# push learner, primitive-server and 2 actors, for SECONDS; prints each
# actor's "no answer" warnings, its last metrics (env steps, candidate
# misses) and the candidate latency percentiles the actors report.
#
#   QMP=target/release/qmp lab/scripts/secured_candidates.sh tcp|quic|quic-noacl|mixed|socket [SECONDS]
#
# socket: the secured deploy's machine-local link (deploy/secure.yaml): the
# router listens on QUIC and on a Unix socket, every role connects to the
# socket with its password, access control on (NOACL=1: off).
# quic-noacl: QUIC with the router's access control switched off, to tell
# the transport's cost from the access control's. mixed: the router listens
# on both, and only the roles in $QUIC_ROLES (learner primitive-server actor)
# connect over QUIC, to find the link that stalls. QUIC_SUFFIX is appended
# to the QUIC endpoints, for Zenoh's link options: `?multistream=0`,
# `#initial_mtu=9000`, ...
#
# Until 2026-12-23 the secured link was TLS over TCP, whose modes are in
# this script's history (git log -- lab/scripts/tls_candidates.sh).
set -euo pipefail
mode=${1:?usage: secured_candidates.sh tcp|quic|quic-noacl|mixed|socket [SECONDS]}
secs=${2:-40}
qmp=${QMP:-target/release/qmp}
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null; wait 2>/dev/null; rm -rf "$work"' EXIT
port=$((20000 + RANDOM % 20000))
export QMP_RUN=secprobe QMP_LOG=${QMP_LOG:-info,zenoh=warn,qmp_actor=debug}
case $mode in
  tcp) ep=tcp/127.0.0.1:$port; conf() { :; } ;;
  mixed)
    deploy/certs.sh "$work/certs" >/dev/null
    # Its TCP roles carry no configuration: no access control, no passwords.
    sed -i -e 's/enabled: true/enabled: false/' -e '/usrpwd/d' "$work/certs/router.json5"
    listen=quic/127.0.0.1:$port,tcp/127.0.0.1:$((port + 1))
    ep=tcp/127.0.0.1:$((port + 1)) ;;
  quic|quic-noacl)
    deploy/certs.sh "$work/certs" >/dev/null
    [ "$mode" != quic-noacl ] || sed -i 's/enabled: true/enabled: false/' "$work/certs/router.json5"
    ep=quic/127.0.0.1:$port${QUIC_SUFFIX:-}
    conf() { echo "--zenoh-config $work/certs/$1.json5"; } ;;
  socket)
    deploy/certs.sh "$work/certs" >/dev/null
    listen=quic/127.0.0.1:$port,unixsock-stream/$work/router.sock
    ep=unixsock-stream/$work/router.sock
    [ -z "${NOACL:-}" ] || sed -i 's/enabled: true/enabled: false/' "$work/certs/router.json5"
    conf() { echo "--zenoh-config $work/certs/$1.json5"; } ;;
  *) echo "unknown mode $mode" >&2; exit 2 ;;
esac
if [ "$mode" = mixed ]; then
  conf() { [ "$1" = router ] || [[ " ${QUIC_ROLES:-} " = *" $1 "* ]] && echo "--zenoh-config $work/certs/$1.json5"; true; }
  epof() { [[ " ${QUIC_ROLES:-} " = *" $1 "* ]] && echo "quic/127.0.0.1:$port" || echo "$ep"; }
else
  [ "$mode" = socket ] || listen=$ep
  epof() { echo "$ep"; }
fi
# shellcheck disable=SC2046
"$qmp" router --listen "$listen" $(conf router) >"$work/router.log" 2>&1 &
sleep 1
client() { echo "--mode client --connect $(epof "$1") $(conf "$1")"; }
# shellcheck disable=SC2046
"$qmp" learner push --cycles 1000 ${FREE_RUN---free-run} --out "$work/run" $(client learner) >"$work/learner.log" 2>&1 &
# shellcheck disable=SC2046
"$qmp" primitive-server $(client primitive-server) >"$work/prims.log" 2>&1 &
for i in 1 2; do
  # shellcheck disable=SC2046
  QMP_ACTOR_ID=a$i "$qmp" actor $(client actor) >"$work/actor$i.log" 2>&1 &
done
sleep "$secs"
for i in 1 2; do
  echo "actor $i: $(grep -c 'no answer' "$work/actor$i.log" || true) warnings"
done
# The actors' last metrics: env steps and candidate misses.
timeout 8 "$qmp" tap --json --run "$QMP_RUN" $(client tap) 2>/dev/null |
  python3 -c '
import json, sys
seen = {}
for line in sys.stdin:
    m = json.loads(line)
    if m.get("role") == "actor":
        seen[m["id"]] = (m.get("env_steps"), m.get("candidate_misses"), m.get("steps_without_primitives"))
    if len(seen) == 2:
        break
for k, (steps, misses, without) in sorted(seen.items()):
    print(f"actor {k}: env_steps {steps} candidate_misses {misses} steps_without_primitives {without}")' || true
grep -h "candidate latency" "$work"/actor1.log | sed "s/.*p50/p50/" | tail -6 || true
tail -2 "$work/learner.log"
# CPU seconds per process over the run (where the transport's cost lands).
ps -o cputime=,args= -p "$(jobs -p | paste -sd, -)" | sed "s| $work[^ ]*||g; s|--zenoh-config||; s|$qmp|qmp|" | cut -c1-60
