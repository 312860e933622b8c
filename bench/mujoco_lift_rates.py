"""How often random actions move, lift and hold the block in MuJoCo's
FetchPickAndPlace (Gymnasium-Robotics): the reference physics' side of the
comparison in docs/results.md ("Why the lift comes late").

Our side is `qmp train pick-and-place --method her --cycles 1 --set
warmup_steps=100000 --out DIR` (2,000 uniform random warm-up episodes)
followed by `qmp episodes DIR` (its cycle-0 row); the thresholds here are the
same (block centre 1 cm sideways, 2 cm and 5 cm above its resting height,
still 2 cm up at the last step).

Setup (gymnasium-robotics 1.4.2 breaks on mujoco >= 3.12, whose joint types
no longer compare equal to mujoco's own constants):
    python3 -m venv venv && venv/bin/pip install gymnasium-robotics "mujoco==3.11.0" numpy
    OMP_NUM_THREADS=1 venv/bin/python bench/mujoco_lift_rates.py --episodes 2000 --seed 0
Prints one JSON line.
"""
import argparse
import json
import os
import time
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")
warnings.filterwarnings("ignore")

import numpy as np
import gymnasium as gym
import gymnasium_robotics
import mujoco

gym.register_envs(gymnasium_robotics)


def newest_pick_and_place():
    ids = [k for k in gym.registry if k.startswith("FetchPickAndPlace-v")]
    return max(ids, key=lambda k: int(k.rsplit("-v", 1)[1]))


def table_top_z(u):
    table_id = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_BODY, "table0")
    gid = [g for g in range(u.model.ngeom) if u.model.geom_bodyid[g] == table_id][0]
    return float(u.data.geom_xpos[gid][2] + u.model.geom_size[gid][2])


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", choices=["uniform", "noisy-down"], default="uniform")
    p.add_argument("--steps", type=int, default=50)
    args = p.parse_args()

    env_id = newest_pick_and_place()
    env = gym.make(env_id)
    rng = np.random.default_rng(args.seed)

    lift01 = lift02 = lift05 = final02 = touched = 0
    steps_above02 = []
    first_obs = None
    table_top = None
    n_steps = 0
    # Gripper displacement per step in free space (block at least 12 cm from
    # the grip point, grip at least 5 cm above the table, before and after the
    # step), as crates/sim/examples/random_lifts.rs measures it on our side.
    free_steps, free_moved = 0, 0.0
    t0 = time.perf_counter()
    for ep in range(args.episodes):
        obs, _ = env.reset(seed=args.seed) if ep == 0 else env.reset()
        if ep == 0:
            first_obs = obs
            table_top = table_top_z(env.unwrapped)
        free = lambda o: np.linalg.norm(o[3:6] - o[0:3]) >= 0.12 and o[2] >= table_top + 0.05
        prev = obs["observation"]
        start = np.array(obs["achieved_goal"], dtype=float)
        z0 = start[2]
        zs = [z0]
        max_xy = 0.0
        for _ in range(args.steps):
            a = rng.uniform(-1.0, 1.0, size=4)
            if args.policy == "noisy-down":
                a[2] = rng.uniform(-1.0, 0.2)
            obs, _, _, _, _ = env.step(a)
            n_steps += 1
            o = obs["observation"]
            if free(prev) and free(o):
                free_steps += 1
                free_moved += float(np.linalg.norm(o[0:3] - prev[0:3]))
            prev = o
            ag = obs["achieved_goal"]
            zs.append(float(ag[2]))
            max_xy = max(max_xy, float(np.linalg.norm(ag[:2] - start[:2])))
        dz = np.array(zs) - z0
        lift01 += dz.max() >= 0.01
        lift02 += dz.max() >= 0.02
        lift05 += dz.max() >= 0.05
        final02 += dz[-1] >= 0.02
        touched += max_xy >= 0.01
        steps_above02.append(int((dz >= 0.02).sum()))
    dt = time.perf_counter() - t0
    n = args.episodes

    out = {
        "env_id": env_id,
        "policy": args.policy,
        "episodes": n,
        "steps_per_episode": args.steps,
        "seed": args.seed,
        "versions": {
            "gymnasium": gym.__version__,
            "gymnasium_robotics": gymnasium_robotics.__version__,
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
        },
        "frac_maxlift_ge_0.01": lift01 / n,
        "frac_maxlift_ge_0.02": lift02 / n,
        "frac_maxlift_ge_0.05": lift05 / n,
        "frac_final_lift_ge_0.02": final02 / n,
        "frac_touched_xy_ge_0.01": touched / n,
        "mean_steps_lift_ge_0.02": float(np.mean(steps_above02)),
        "grip_step_cm_free": 100 * free_moved / max(free_steps, 1),
        "free_step_share": free_steps / n_steps,
        "steps_per_s": n_steps / dt,
        "first_reset": {
            "block_z": float(first_obs["achieved_goal"][2]),
            "gripper_pos": [float(x) for x in first_obs["observation"][0:3]],
            "table_top_z": table_top,
        },
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
