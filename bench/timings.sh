#!/usr/bin/env bash
# Every timing the docs quote, in one run, on an otherwise idle machine:
#   bench/timings.sh [OUT]        (default OUT: lab/logs/timings-<host>-<date>.log)
# The simulator (docs/sim.md), DDPG updates and a push cycle (docs/learner.md),
# the Q-switch (docs/qmp.md), seconds per cycle embedded and distributed for
# pick-obstacle and pick-and-throw (docs/results.md), and the distributed
# bench (docs/distributed.md). Takes about 15 minutes on 2 cores; the CPU
# model heads the log because every figure depends on it.
set -euo pipefail
cd "$(dirname "$0")/.."
qmp=${QMP:-target/release/qmp}
[ -x "$qmp" ] || cargo build --release
out=${1:-lab/logs/timings-$(hostname -s)-$(date +%F).log}
{
  echo "# $(date -u +%FT%TZ) $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2-) x $(nproc), commit $(git describe --always --dirty)"
  "$qmp" bench sim --steps 50000
  "$qmp" bench learner
  # The switch on each kernel, three times, and HER's noisy actor in its
  # place. The AMX kernels are an opt-in (`--switch-kernel`, default f32);
  # on a CPU without AMX only f32 is measured. The rest (the cycles and the
  # distributed bench) runs the switch in f32.
  kernels=(f32) fast=f32
  if grep -q amx_tile /proc/cpuinfo; then kernels=(amx-int8 amx-bf16 f32) fast=amx-int8; fi
  for _ in 1 2 3; do
    for k in "${kernels[@]}"; do
      "$qmp" bench qmp --task push --switch-kernel "$k"
    done
    "$qmp" bench qmp --task push --behaviour her
  done
  "$qmp" bench qmp --task push --envs 32 --random-eps 0 --switch-kernel "$fast"
  for tm in "pick-obstacle qmp" "pick-obstacle her" "pick-obstacle curriculum" \
            "pick-and-throw qmp" "pick-and-throw her" "pick-and-throw curriculum"; do
    # shellcheck disable=SC2086 # two words: task and method
    QMP=$qmp experiments/seconds-per-cycle.sh $tm
  done
  "$qmp" bench distributed
} 2>&1 | tee "$out"
