#!/usr/bin/env bash
# Candidate-query misses over plain TCP against TLS, on loopback, processes:
# router, free-running push learner, primitive-server and 2 actors, for
# SECONDS; prints each actor's "no answer" warnings and the candidate
# latency percentiles the actors report.
#
#   QMP=target/release/qmp lab/scripts/tls_candidates.sh tcp|tls|tls-noacl|quic|mixed [SECONDS]
#
# tls-noacl: TLS with the router's access control switched off, to tell
# the transport's cost from the access control's. mixed: the router listens
# on both, and only the roles in $TLS_ROLES (learner primitive-server actor)
# connect over TLS, to find the link that stalls.
set -euo pipefail
mode=${1:?usage: tls_candidates.sh tcp|tls|tls-noacl|quic|mixed [SECONDS]}
secs=${2:-40}
qmp=${QMP:-target/release/qmp}
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null; wait 2>/dev/null; rm -rf "$work"' EXIT
port=$((20000 + RANDOM % 20000))
export QMP_RUN=tlsprobe QMP_LOG=${QMP_LOG:-info,zenoh=warn,qmp_actor=debug}
case $mode in
  tcp) ep=tcp/127.0.0.1:$port; conf() { :; } ;;
  mixed)
    deploy/certs.sh "$work/certs" >/dev/null
    sed -i 's/enabled: true/enabled: false/' "$work/certs/router.json5"
    listen=tls/127.0.0.1:$port,tcp/127.0.0.1:$((port + 1))
    ep=tcp/127.0.0.1:$((port + 1)) ;;
  tls|tls-noacl|quic)
    deploy/certs.sh "$work/certs" >/dev/null
    [ "$mode" != tls-noacl ] || sed -i 's/enabled: true/enabled: false/' "$work/certs/router.json5"
    ep=tls/127.0.0.1:$port
    [ "$mode" != quic ] || ep=quic/127.0.0.1:$port
    conf() { echo "--zenoh-config $work/certs/$1.json5"; } ;;
  *) echo "unknown mode $mode" >&2; exit 2 ;;
esac
if [ "$mode" = mixed ]; then
  conf() { [ "$1" = router ] || [[ " ${TLS_ROLES:-} " = *" $1 "* ]] && echo "--zenoh-config $work/certs/$1.json5"; true; }
  epof() { [[ " ${TLS_ROLES:-} " = *" $1 "* ]] && echo "tls/127.0.0.1:$port" || echo "$ep"; }
else
  listen=$ep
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
  echo "actor $i: $(grep -c 'no answer' "$work/actor$i.log" || true) misses"
done
grep -h "candidate latency" "$work"/actor1.log | sed "s/.*p50/p50/" | tail -6 || true
tail -2 "$work/learner.log"
