"""Env steps per second from Python: qmp's pick-and-place against MuJoCo's, in one run.

    python bench.py [--steps N] [--envs N] [--rounds N]

Measures, through Gymnasium in this process, with uniform random actions drawn
beforehand: Gymnasium-Robotics' FetchPickAndPlace (MuJoCo) as ``gym.make``
gives it, alone and in Gymnasium's ``SyncVectorEnv``, and qmp's
``qmp/FetchPickAndPlace-v0`` as ``gym.make`` gives it and in the native
vector environment (one thread, and one per core). The measurements take
turns for ``--rounds`` rounds, so that a busy machine slows each alike; the
median round is reported, with each rate's ratio to MuJoCo's single
environment. Without ``gymnasium-robotics`` and ``mujoco`` installed, ours
alone are measured.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import gymnasium as gym
import numpy as np

# This script sits beside the package's sources, which lack the compiled
# module: import the installed package instead.
_here = os.path.dirname(os.path.abspath(__file__))
sys.path = [p for p in sys.path if os.path.abspath(p or os.curdir) != _here]
import qmp_fetch  # noqa: E402

MUJOCO_IDS = ("FetchPickAndPlace-v4", "FetchPickAndPlace-v3", "FetchPickAndPlace-v2")


def mujoco_id() -> str | None:
    """The newest FetchPickAndPlace that the installed Gymnasium-Robotics registers, if any."""
    try:
        import gymnasium_robotics
    except ImportError:
        return None
    gym.register_envs(gymnasium_robotics)
    return next((i for i in MUJOCO_IDS if i in gym.registry), None)


def single_rate(env_id: str, steps: int, actions: np.ndarray) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    start = time.perf_counter()
    for k in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[k % len(actions)])
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def vector_rate(envs: gym.vector.VectorEnv, steps: int, actions: np.ndarray) -> float:
    """Sub-environment steps per second; the vector envs reset themselves."""
    n = envs.num_envs
    envs.reset(seed=0)
    calls = max(1, steps // n)
    batches = actions[: (len(actions) // n) * n].reshape(-1, n, actions.shape[1])
    start = time.perf_counter()
    for k in range(calls):
        envs.step(batches[k % len(batches)])
    rate = calls * n / (time.perf_counter() - start)
    envs.close()
    return rate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20_000, help="env steps per measurement of qmp (MuJoCo: a tenth)")
    p.add_argument("--envs", type=int, default=32, help="environments in each vector env")
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()

    actions = np.random.default_rng(0).uniform(-1, 1, size=(4096, 4)).astype(np.float32)
    ours = qmp_fetch.ENV_IDS["pick-and-place"]
    theirs = mujoco_id()
    cores = os.cpu_count() or 1
    # The slower side gets fewer steps, so that each measurement takes seconds.
    slow_steps = max(args.envs, args.steps // 10)
    cases = {
        f"qmp single ({ours})": lambda: single_rate(ours, args.steps, actions),
        f"qmp vector x{args.envs}, 1 thread": lambda: vector_rate(
            gym.make_vec(ours, num_envs=args.envs, vectorization_mode="vector_entry_point"), args.steps, actions),
        f"qmp vector x{args.envs}, {cores} threads": lambda: vector_rate(
            gym.make_vec(ours, num_envs=args.envs, vectorization_mode="vector_entry_point", num_threads=cores),
            args.steps, actions),
    }
    if theirs is not None:
        cases = {
            f"mujoco single ({theirs})": lambda: single_rate(theirs, slow_steps, actions),
            f"mujoco sync vector x{args.envs}": lambda: vector_rate(
                gym.make_vec(theirs, num_envs=args.envs, vectorization_mode="sync"), slow_steps, actions),
            **cases,
        }
    rates: dict[str, list[float]] = {name: [] for name in cases}
    for r in range(args.rounds):
        for name, run in cases.items():
            rates[name].append(run())
        print(f"round {r + 1}: " + ", ".join(f"{n} {v[-1]:,.0f}" for n, v in rates.items()), flush=True)

    medians = {name: statistics.median(v) for name, v in rates.items()}
    base = next(iter(medians.values())) if theirs is not None else None
    machine = platform.processor() or platform.machine()
    print(f"\nenv steps/s, median of {args.rounds} rounds ({machine}, {cores} cores)")
    for name, rate in medians.items():
        ratio = f"  {rate / base:5.1f}x mujoco single" if base else ""
        print(f"  {name:<40} {rate:>10,.0f}{ratio}")
    print(json.dumps({"steps_per_s": {n: round(v) for n, v in medians.items()}, "mujoco": theirs}))


if __name__ == "__main__":
    main()
