"""Where the gripper goes in MuJoCo's FetchPickAndPlace under a fingerprint
behaviour: how often it stands outside qmp's workspace clamp (x 1.05-1.55,
y 0.40-1.10, z 0.40-0.90) and how far from the block it ends up.

Our simulator clamps the gripper's target to that box (crates/sim/src/task.rs,
`Task::workspace`); MuJoCo's Fetch has no clamp, its arm's reach is the
bound. A behaviour that drifts out of the box in MuJoCo stays boxed in near
the block here, which shows in the fingerprint's touch rows.

    venv/bin/python lab/scripts/workspace_probe.py --behaviour her:lab/fingerprint/policies/her-c5 --episodes 1000
    venv/bin/python lab/scripts/workspace_probe.py --extremes   # the gripper driven along each axis for 100 steps
Setup as lab/scripts/fingerprint_mujoco.py (gymnasium-robotics 1.4.2, mujoco 3.3.7).
Prints one JSON line.
"""
import argparse
import json
import os
import sys
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")
warnings.filterwarnings("ignore")
sys.path.insert(0, os.path.dirname(__file__))

import numpy as np

from fingerprint_mujoco import ENV_IDS, TOUCH, Actor, behaviour_action

LO = np.array([1.05, 0.40, 0.40])
HI = np.array([1.55, 1.10, 0.90])


def extremes(env):
    """Where the gripper gets when driven at full speed along one axis, after 25, 50 and 100 steps."""
    out = {}
    for name, d in [("+x", [1, 0, 0]), ("-x", [-1, 0, 0]), ("+y", [0, 1, 0]), ("-y", [0, -1, 0]),
                    ("+z", [0, 0, 1]), ("-z", [0, 0, -1])]:
        env.reset(seed=1)
        at = {}
        for t in range(1, 101):
            o, *_ = env.step(np.array(d + [0.0], dtype=np.float32))
            if t in (25, 50, 100):
                at[t] = [round(float(x), 3) for x in o["observation"][0:3]]
        out[name] = at
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--extremes", action="store_true", help="drive the gripper along each axis instead")
    p.add_argument("--behaviour", default="uniform", help="uniform or her:POLICY_DIR")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=10000, help="episode i resets with seed + i")
    args = p.parse_args()
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make(ENV_IDS["pick-and-place"])
    if args.extremes:
        print(json.dumps(extremes(env)))
        return
    actor = Actor(args.behaviour[4:]) if args.behaviour.startswith("her:") else None
    outside = {"x<": 0, "x>": 0, "y<": 0, "y>": 0, "z>": 0}
    steps = touched = 0
    z_max, x_min, x_max = [], [], []
    for i in range(args.episodes):
        rng = np.random.default_rng([args.seed, i])
        o, _ = env.reset(seed=args.seed + i)
        b0 = o["observation"][3:6].copy()
        hit = False
        grips = []
        done = False
        while not done:
            o, _, term, trunc, _ = env.step(behaviour_action(actor, rng, o))
            g = o["observation"][0:3]
            grips.append(g.copy())
            hit |= bool(np.linalg.norm(o["observation"][3:6] - b0) >= TOUCH)
            outside["x<"] += g[0] < LO[0]
            outside["x>"] += g[0] > HI[0]
            outside["y<"] += g[1] < LO[1]
            outside["y>"] += g[1] > HI[1]
            outside["z>"] += g[2] > HI[2]
            steps += 1
            done = term or trunc
        touched += hit
        grips = np.array(grips)
        z_max.append(grips[:, 2].max())
        x_min.append(grips[:, 0].min())
        x_max.append(grips[:, 0].max())
    q = lambda v: [round(float(x), 3) for x in np.quantile(v, [0.1, 0.5, 0.9])]
    print(json.dumps({
        "behaviour": args.behaviour, "episodes": args.episodes, "touched": touched / args.episodes,
        "steps_outside_share": {k: round(int(v) / steps, 4) for k, v in outside.items()},
        "episode_z_max_q10_50_90": q(z_max), "episode_x_min_q10_50_90": q(x_min),
        "episode_x_max_q10_50_90": q(x_max),
    }))


if __name__ == "__main__":
    main()
