"""Where push's "coasting" comes from in MuJoCo's FetchPush-v4: the twin of
lab/examples/coast_probe.rs (whose doc says what it counts). Prints one JSON line.

    venv/bin/python lab/scripts/coast_probe_mujoco.py [--episodes 3000] [--seed 10000]
"""
import argparse
import json
import warnings

warnings.filterwarnings("ignore")
import numpy as np

FREE, ON_TABLE = 0.09, -0.02
BINS = [0.0005, 0.002, 0.005, 0.02, float("inf")]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--seed", type=int, default=10000)
    args = p.parse_args()
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchPush-v4")
    steps, path = [0] * len(BINS), [0.0] * len(BINS)
    moving = tilted = 0
    for i in range(args.episodes):
        rng = np.random.default_rng([args.seed, i])
        o, _ = env.reset(seed=args.seed + i)
        prev = o["observation"].copy()
        z0 = prev[5]
        done = False
        while not done:
            o, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            done = term or trunc
            o = o["observation"].copy()
            free = np.linalg.norm(prev[6:9]) > FREE and np.linalg.norm(o[6:9]) > FREE
            on = prev[5] - z0 > ON_TABLE and o[5] - z0 > ON_TABLE
            if free and on:
                d = float(np.linalg.norm(o[3:5] - prev[3:5]))
                k = next(j for j, e in enumerate(BINS) if d < e)
                steps[k] += 1
                path[k] += d
                if d >= 0.002:
                    moving += 1
                    tilted += int(max(abs(o[11]), abs(o[12])) > np.radians(5))
            prev = o
    print(json.dumps({"sim": "mujoco", "episodes": args.episodes, "bins_m": [str(b) for b in BINS],
                      "free_steps": steps, "path_m": path, "moving_steps": moving, "moving_tilted_5deg": tilted}))


if __name__ == "__main__":
    main()
