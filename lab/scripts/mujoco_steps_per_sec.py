"""MuJoCo's FetchPickAndPlace-v4 steps per second under uniform random
actions, one environment, resets included: the other side of
`qmp bench sim --task pick-and-place [--physics original]` (docs/sim.md, "Speed").

    VENV/bin/python lab/scripts/mujoco_steps_per_sec.py [--steps 5000]

Needs gymnasium-robotics 1.4.2 and mujoco 3.3.7 (python/pyproject.toml's test extra).
"""
import argparse
import json
import time

import gymnasium as gym
import gymnasium_robotics
import numpy as np


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5000)
    args = p.parse_args()
    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchPickAndPlace-v4")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(args.steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        if terminated or truncated:
            env.reset()
    rate = args.steps / (time.perf_counter() - start)
    print(json.dumps({"env": "FetchPickAndPlace-v4", "steps": args.steps, "steps_per_sec": round(rate)}))


if __name__ == "__main__":
    main()
