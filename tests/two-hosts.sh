#!/usr/bin/env bash
# Two hosts with their own addresses, as two network namespaces joined by a
# veth pair (the link between the machines): host A runs the run's router,
# the learner and a primitive-server; host B runs actors. The bytes on the
# link (both directions, `ip -s link`) over a window at the paper's pace:
#   one actor behind B's own router and primitive-server   (deploy/actors.yaml)
#   four actors behind B's own router and primitive-server (deploy/actors.yaml)
#   four actors that connect to A's router directly
# Passes when four actors behind their router cost at most 1.3x one actor,
# and at most a third of the same four connecting directly, and when A's
# primitive-server answers no query while B has its own (the candidate
# queries stay on B: each server's `requests` over the window, from the tap).
#
#   tests/two-hosts.sh [--secure] [--free-run] [--machines M] [WINDOW_SECONDS]   # root; QMP_BIN, default target/release/qmp
#
# --secure: the same as deploy/secure.yaml and deploy/actors-secure.yaml run
# it: QUIC with mutual TLS between the hosts, each host's own roles on its
# router's Unix socket, a password per role and the routers' access control
# (deploy/certs.sh). --free-run: the learner trains as fast as it
# can and the actors run free (`qmp learner --free-run`): the same figures,
# printed only (free actors send episodes in proportion to their number,
# so the bars above do not apply). --machines M: the scaling model's
# measurement (docs/distributed.md) instead of the three layouts: M - 1
# actors' hosts (B, C, ...), each with its own router, primitive-server and
# 2 actors, all at once; the figures are printed, with each host's link.
# Prints one JSON line per layout, then "N passed, M failed". Everything it
# makes (namespaces, processes, certificates) is removed on exit; every
# wait is bounded.
set -uo pipefail
cd "$(dirname "$0")/.."
secure= free= machines=
[ "${1:-}" = --secure ] && { secure=1; shift; }
[ "${1:-}" = --free-run ] && { free=1; shift; }
[ "${1:-}" = --machines ] && { machines=${2:?--machines M}; shift 2; }
[ -z "$machines" ] || [[ "$machines" =~ ^[0-9]+$ && "$machines" -ge 2 && "$machines" -le 9 ]] ||
  { echo "--machines takes 2 to 9, not $machines" >&2; exit 2; }
window=${1:-30}
qmp=${QMP_BIN:-${CARGO_TARGET_DIR:-target}/release/qmp}
qmp=$(cd "$(dirname "$qmp")" && pwd)/$(basename "$qmp")
[ -x "$qmp" ] || { echo "no $qmp: cargo build --release first" >&2; exit 1; }
[ "$(id -u)" = 0 ] || { echo "network namespaces need root" >&2; exit 1; }

# Host A and the actors' hosts 1..hosts (host 1 is B), each joined to a
# bridge in A by a veth pair: host i's end of it is its link to A.
hosts=$(( ${machines:-2} - 1 ))
A=qmpa$$ run=two$$
host_ns() { echo "qmpb$1-$$"; }
host_link() { echo "vb$1-$$"; }
tmp=$(mktemp -d)
pids_a=() pids_b=()
cleanup() {
  kill "${pids_b[@]}" "${pids_a[@]}" 2>/dev/null
  for _ in 1 2 3 4 5; do kill -0 "${pids_b[@]}" "${pids_a[@]}" 2>/dev/null || break; sleep 1; done
  kill -9 "${pids_b[@]}" "${pids_a[@]}" 2>/dev/null
  wait 2>/dev/null
  ip netns del "$A" 2>/dev/null
  for i in $(seq "$hosts"); do ip netns del "$(host_ns "$i")" 2>/dev/null; done
  [ "${failed:-1}" = 0 ] || { rm -rf "${QMP_TWO_HOSTS_LOGS:-/tmp/qmp-two-hosts-logs}"; cp -r "$tmp" "${QMP_TWO_HOSTS_LOGS:-/tmp/qmp-two-hosts-logs}"; }
  rm -rf "$tmp"
}
trap cleanup EXIT INT TERM

ip netns add "$A" || exit 1
ip -n "$A" link add br0 type bridge && ip -n "$A" addr add 10.77.0.1/24 dev br0 || exit 1
ip -n "$A" link set lo up && ip -n "$A" link set br0 up
for i in $(seq "$hosts"); do
  ns=$(host_ns "$i") link=$(host_link "$i")
  ip netns add "$ns" || exit 1
  ip link add "va$i-$$" netns "$A" type veth peer name "$link" netns "$ns" || exit 1
  ip -n "$A" link set "va$i-$$" master br0 && ip -n "$A" link set "va$i-$$" up
  ip -n "$ns" addr add "10.77.0.$((1 + i))/24" dev "$link"
  ip -n "$ns" link set lo up && ip -n "$ns" link set "$link" up
done

proto=tcp
cfg() { :; }
here() { echo "tcp/127.0.0.1:7447"; } # where a host's own roles reach its router
if [ -n "$secure" ]; then
  proto=quic
  here() { echo "unixsock-stream/$tmp/router-$1.sock"; }
  QMP_CERTS_SAN=10.77.0.1 deploy/certs.sh "$tmp/certs" router router-b learner primitive-server primitive-server-b actor tap >/dev/null || exit 1
  cfg() { echo --zenoh-config "$tmp/certs/$1.json5"; }
fi
# (Simple commands, not functions, so that `$!` is the role's own pid.)
in_a=(ip netns exec "$A")
export QMP_LOG=${QMP_LOG:-warn,zenoh=error} QMP_RUN=$run

# Host A: the run's router, the learner (push with QMP-HER, as shipped),
# its primitive-server, a tap.
a_listen=$proto/0.0.0.0:7447
[ -z "$secure" ] || a_listen+=,$(here a)
"${in_a[@]}" "$qmp" router --listen "$a_listen" $(cfg router) 2>"$tmp/router-a.err" &
pids_a+=($!)
sleep 1
a_net() { echo --mode client --connect "$(here a)" $(cfg "$1"); }
"${in_a[@]}" "$qmp" learner push --method qmp --cycles 1000 --out "$tmp/run" ${free:+--free-run} $(a_net learner) \
  >/dev/null 2>"$tmp/learner.err" &
pids_a+=($!)
"${in_a[@]}" "$qmp" primitive-server --id primitives-a --site a $(a_net primitive-server) 2>"$tmp/server-a.err" &
pids_a+=($!)
"${in_a[@]}" "$qmp" tap --json --every 1 $(a_net tap) >"$tmp/tap.jsonl" 2>/dev/null &
pids_a+=($!)

link_bytes() { # host: the bytes its link to A has carried, both ways
  ip -n "$(host_ns "$1")" -s -j link show "$(host_link "$1")" | python3 -c '
import json, sys
s = json.load(sys.stdin)[0]["stats64"]
print(s["rx"]["bytes"] + s["tx"]["bytes"])'; }
# The learner's last line on the tap, as JSON ({} before the first).
learner_line() { grep '"role":"learner"' "$tmp/tap.jsonl" | tail -1 || echo '{}'; }
out_of_warmup() { learner_line | python3 -c 'import json,sys; m=json.loads(sys.stdin.read() or "{}"); sys.exit(0 if m.get("warmup") is False else 1)'; }
actors_alive() { learner_line | python3 -c "import json,sys; m=json.loads(sys.stdin.read() or '{}'); sys.exit(0 if m.get('actors_alive', 0) >= $1 else 1)"; }
within() { local until=$((SECONDS + $1)); shift; until "$@"; do [ $SECONDS -lt "$until" ] || return 1; sleep 1; done; }

# An actors' host in one of two layouts: N actors behind its own router
# and primitive-server (its own site), or N actors straight to A's router,
# asking A's server (site a). Host 1 is B (site b), host 2 C, and so on.
letters=abcdefghij
b_up() { # layout actors [host]
  local host=${3:-1} at site=a
  local name=${letters:$host:1}
  local in_b=(ip netns exec "$(host_ns "$host")")
  if [ "$1" = own-router ]; then
    "${in_b[@]}" "$qmp" router --listen "$(here "$name")" --connect "$proto/10.77.0.1:7447" $(cfg router-b) \
      2>"$tmp/router-$name.err" &
    pids_b+=($!)
    sleep 1
    at=$(here "$name") site=$name
    "${in_b[@]}" "$qmp" primitive-server --id "primitives-$name" --site "$name" --mode client --connect "$at" $(cfg primitive-server-b) \
      2>"$tmp/server-$name.err" &
    pids_b+=($!)
  else
    at="$proto/10.77.0.1:7447"
  fi
  for i in $(seq "$2"); do
    "${in_b[@]}" "$qmp" actor --id "$name$i" --site "$site" --envs 2 --mode client --connect "$at" $(cfg actor) >/dev/null 2>"$tmp/actor-$name$i.err" &
    pids_b+=($!)
  done
}
b_down() { kill "${pids_b[@]}" 2>/dev/null; wait "${pids_b[@]}" 2>/dev/null; pids_b=(); }

passed=0 failed=0
check() { local name=$1; shift; if "$@"; then echo "ok - $name"; passed=$((passed + 1)); else echo "not ok - $name"; failed=$((failed + 1)); fi; }

declare -A bytes queries_a
measure() { # layout actors [hosts]: the actors on each of the first hosts
  local n=${3:-1} h
  for h in $(seq "$n"); do b_up "$1" "$2" "$h"; done
  within 120 actors_alive $(($2 * n)) && within 180 out_of_warmup || { echo "layout $1 x$2 never trained" >&2; tail -5 "$tmp"/*.err >&2; return 1; }
  sleep 5
  local b0=() l0 t0=$SECONDS; l0=$(wc -l <"$tmp/tap.jsonl")
  for h in $(seq "$n"); do b0+=("$(link_bytes "$h")"); done
  sleep "$window"
  local links=() dt=$((SECONDS - t0))
  for h in $(seq "$n"); do links+=($(( ($(link_bytes "$h") - b0[h - 1]) / dt ))); done
  local per_s=${links[0]} links_json
  links_json=$(IFS=,; echo "[${links[*]}]")
  bytes[$1-$2]=$per_s
  # The window's tap lines: the learner's publications (the sum of its
  # per-second rate) and each primitive-server's queries answered.
  local summary
  summary=$(tail -n +"$((l0 + 1))" "$tmp/tap.jsonl" | python3 -c "
import json, sys
rows = [json.loads(l) for l in sys.stdin if l.startswith('{')]
learner = [r for r in rows if r.get('role') == 'learner']
m = learner[-1] if learner else {}
first, last = {}, {}
for r in rows:
    if r.get('role') == 'primitive-server':
        first.setdefault(r['id'], r.get('requests', 0))
        last[r['id']] = r.get('requests', 0)
queries = {k: last[k] - first[k] for k in sorted(last)}
publications = sum(r.get('weights_per_s', 0) for r in learner) * $dt / max(len(learner), 1)
print(json.dumps({'bench': 'two-hosts', 'secure': bool('$secure'), 'free_run': bool('$free'), 'layout': '$1', 'actors': $2, 'window_s': $dt,
                  'machines': $n + 1, 'link_bytes_per_s': $per_s, 'links_bytes_per_s': $links_json, 'publications': round(publications, 1),
                  'link_bytes_per_publication': round($per_s * $dt / publications) if publications else None,
                  'weights_bytes': m.get('weights_bytes', 0), 'updates_per_s': round(m.get('updates_per_s', 0)),
                  'env_steps_per_s': round(m.get('env_steps_per_s', 0)), 'server_queries': queries,
                  'actors_alive': m.get('actors_alive', 0)}))")
  echo "$summary"
  queries_a[$1-$2]=$(python3 -c 'import json, sys; print(json.loads(sys.argv[1])["server_queries"].get("primitives-a", 0))' "$summary")
  b_down
}

if [ -n "$machines" ]; then
  measure own-router 2 "$hosts" || { echo "0 passed, 1 failed"; exit 1; }
  failed=0
  exit 0
fi
measure own-router 1 &&
  measure own-router 4 &&
  measure direct 4 || { echo "0 passed, 1 failed"; exit 1; }
[ -z "$free" ] || exit 0
one=${bytes[own-router-1]} four=${bytes[own-router-4]} direct=${bytes[direct-4]}
check "four actors behind their router cross the link at most 1.3x one ($four vs $one B/s)" \
  [ $((four * 10)) -le $((one * 13)) ]
check "and at most a third of four connecting directly ($four vs $direct B/s)" [ $((four * 3)) -le "$direct" ]
check "behind B's router, A's primitive-server answered no query (${queries_a[own-router-1]}, ${queries_a[own-router-4]})" \
  [ "${queries_a[own-router-1]}" = 0 -a "${queries_a[own-router-4]}" = 0 ]
check "connecting directly, A's server answered B's queries (${queries_a[direct-4]})" [ "${queries_a[direct-4]}" -gt 0 ]
echo "$passed passed, $failed failed"
[ "$failed" = 0 ]
