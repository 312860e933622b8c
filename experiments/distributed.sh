#!/usr/bin/env bash
# One distributed run on this machine: a learner, a primitive-server and
# ACTORS actors (ENVS environments each) as processes on loopback, at the
# paper's pace (the learner's default), to runs/NAME; beside progress.csv
# it keeps what the learner reported once a second (tap.jsonl) and prints
# one JSON line: the first cycle at 90% and the weights each actor received.
# STOP_AT=0.9 stops the run at its first cycle at that test success.
#   experiments/distributed.sh NAME TASK METHOD SEED CYCLES [learner flags...]
#   experiments/distributed.sh dist-push-qmp-s0 push qmp 0 40
#   QMP=path/to/qmp ACTORS=2 experiments/distributed.sh ...
set -euo pipefail
cd "$(dirname "$0")/.."
name=${1:?name}; task=${2:?task}; method=${3:?method}; seed=${4:?seed}; cycles=${5:?cycles}
shift 5
qmp=${QMP:-target/release/qmp}
[ -x "$qmp" ] || cargo build --release
out=runs/$name
[ -e "$out" ] && { echo "$out exists: remove it or pick another name" >&2; exit 1; }
mkdir -p runs
logs=$(mktemp -d)
run="dist-$$"
port=$((20000 + $$ % 20000))
pids=()
cleanup() { kill "${pids[@]}" 2>/dev/null || true; wait 2>/dev/null || true; }
trap cleanup EXIT INT TERM

"$qmp" router --listen "tcp/127.0.0.1:$port" >/dev/null 2>"$logs/router.err" &
pids+=($!)
sleep 0.5
net=(--mode client --connect "tcp/127.0.0.1:$port")
"$qmp" learner "$task" --method "$method" --seed "$seed" --cycles "$cycles" --out "$out" --run "$run" \
  "${net[@]}" "$@" >"$logs/learner.out" 2>"$logs/learner.err" &
learner=$!
"$qmp" primitive-server --run "$run" "${net[@]}" 2>"$logs/server.err" &
pids+=($!)
for i in $(seq "${ACTORS:-1}"); do
  "$qmp" actor --run "$run" --id "actor-$i" --envs "${ENVS:-4}" "${net[@]}" >/dev/null 2>"$logs/actor-$i.err" &
  pids+=($!)
done
"$qmp" tap --json --every 1 --run "$run" "${net[@]}" >"$logs/tap.jsonl" 2>/dev/null &
pids+=($!)
# STOP_AT=0.9 ends the run (SIGTERM, a clean stop) at its first cycle at that success.
while [ -n "${STOP_AT:-}" ] && kill -0 "$learner" 2>/dev/null; do
  if [ -f "$out/progress.csv" ] && awk -F, -v s="$STOP_AT" 'NR > 1 && $4 >= s { found = 1 } END { exit !found }' "$out/progress.csv"; then
    kill -TERM "$learner"
    break
  fi
  sleep 1
done
wait "$learner" || { tail -20 "$logs/learner.err" >&2; exit 1; }
sleep 1
cp "$logs/tap.jsonl" "$out/tap.jsonl"
python3 - "$out" <<'EOF'
import csv, json, sys
out = sys.argv[1]
rows = list(csv.DictReader(open(f"{out}/progress.csv")))
first = next((int(r["cycle"]) for r in rows if float(r["success_rate"]) >= 0.9), None)
learner = [m for m in map(json.loads, open(f"{out}/tap.jsonl")) if m.get("role") == "learner" and not m.get("warmup", True)]
mean = lambda xs: sum(xs) / max(len(xs), 1)
print(json.dumps({
    "run": out, "cycles": len(rows), "first_90": first,
    "final_success": float(rows[-1]["success_rate"]) if rows else None,
    # (The largest: the learner's last line, after its stop, may carry none.)
    "weights_bytes": max((m["weights_bytes"] for m in learner), default=None),
    "weights_per_s": round(mean([m["weights_per_s"] for m in learner]), 2),
    "weights_mb_per_s_per_actor": round(mean([m["weights_per_s"] * m["weights_bytes"] for m in learner]) / 1e6, 3),
    "policy_lag_updates": round(mean([m["policy_lag_updates"] for m in learner]), 1),
    "updates_per_s": round(mean([m["updates_per_s"] for m in learner]), 1),
    "env_steps_per_s": round(mean([m["env_steps_per_s"] for m in learner])),
}))
EOF
