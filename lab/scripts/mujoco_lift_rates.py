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
    OMP_NUM_THREADS=1 venv/bin/python lab/scripts/mujoco_lift_rates.py --episodes 2000 --seed 0
Prints one JSON line.

--classify adds a second JSON line (the first stays as without it): what the
block was doing at each episode's first step 2 cm up, and how many of each
kind went on to 5 cm, by the rules of `--classify` in
lab/examples/random_lifts.rs (its doc comment defines the kinds:
held, tumbling, tipped, other; and what ended the hold of the held rises that
did not reach 5 cm). Both read only the 25 observation numbers, which have the
same layout in both simulators; the block's tilt comes from its Euler angles
through gymnasium-robotics' own euler2mat. MuJoCo's two fingers move
independently, so the block's offset along the closing axis is measured from
the midpoint of the pads, as on our side.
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
from gymnasium_robotics.utils import rotations

gym.register_envs(gymnasium_robotics)


def newest_pick_and_place():
    ids = [k for k in gym.registry if k.startswith("FetchPickAndPlace-v")]
    return max(ids, key=lambda k: int(k.rsplit("-v", 1)[1]))


def table_top_z(u):
    table_id = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_BODY, "table0")
    gid = [g for g in range(u.model.ngeom) if u.model.geom_bodyid[g] == table_id][0]
    return float(u.data.geom_xpos[gid][2] + u.model.geom_size[gid][2])


# --classify, as in lab/examples/random_lifts.rs: the pad region (block
# centre from the grip point, m), the opening of a pinched block (m), the spin
# that counts as tumbling (rad/s) and the tilt that counts as tipped (degrees).
PAD_X, PAD_Y, PAD_Z = 0.03, 0.01, (-0.045, 0.03)
PINCH_OPENING = (0.03, 0.065)
TUMBLING, TIPPED = 5.0, 20.0
KINDS = ["held", "tumbling", "tipped", "other"]
ENDS = ["fingers_opened", "slipped_out", "lowered_while_held", "episode_ended"]


def look(o, dt):
    """The block as one observation (SPEC section 2 layout) shows it."""
    m = rotations.euler2mat(o[11:14])
    w = o[17:20] / dt
    return {
        "off": (o[6], o[7] - 0.5 * (o[9] - o[10]), o[8]),
        "opening": o[9] + o[10],
        "tilt": float(np.degrees(np.arccos(min(1.0, np.abs(m[2, :]).max())))),
        "spin": float(np.linalg.norm(w)),
        "spin_xz": float(np.hypot(w[0], w[2])),
        # The observation has the block's velocity relative to the gripper.
        "vz": float((o[16] + o[22]) / dt),
    }


def held(lk):
    x, y, z = lk["off"]
    return (
        abs(x) <= PAD_X
        and abs(y) <= PAD_Y
        and PAD_Z[0] <= z <= PAD_Z[1]
        and PINCH_OPENING[0] <= lk["opening"] <= PINCH_OPENING[1]
        and lk["spin_xz"] < TUMBLING
    )


def rise_kind(lk):
    if held(lk):
        return "held"
    if lk["spin"] >= TUMBLING:
        return "tumbling"
    if lk["tilt"] >= TIPPED:
        return "tipped"
    return "other"


def median(v):
    return round(float(np.median(v)), 3) if v else None


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", choices=["uniform", "noisy-down"], default="uniform")
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--classify", action="store_true")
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
    # step), as lab/examples/random_lifts.rs measures it on our side.
    free_steps, free_moved = 0, 0.0
    kinds = {k: {"count": 0, "rose_5cm": 0, "vz": [], "peak_vz": []} for k in KINDS}
    ends = dict.fromkeys(ENDS, 0)
    step_dt = env.unwrapped.dt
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
        peak_vz, rise, end = -np.inf, None, None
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
            if args.classify:
                lk, up = look(o, step_dt), zs[-1] - z0
                if rise is None:
                    peak_vz = max(peak_vz, lk["vz"])
                    if up >= 0.02:
                        rise = (rise_kind(lk), lk["vz"], peak_vz)
                elif rise[0] == "held" and end is None:
                    h = held(lk)
                    if not h or up < 0.02:
                        if h:
                            end = "lowered_while_held"
                        elif lk["opening"] > PINCH_OPENING[1]:
                            end = "fingers_opened"
                        else:
                            end = "slipped_out"
        dz = np.array(zs) - z0
        lift01 += dz.max() >= 0.01
        lift02 += dz.max() >= 0.02
        lift05 += dz.max() >= 0.05
        final02 += dz[-1] >= 0.02
        touched += max_xy >= 0.01
        steps_above02.append(int((dz >= 0.02).sum()))
        if rise is not None:
            k = kinds[rise[0]]
            k["count"] += 1
            k["rose_5cm"] += int(dz.max() >= 0.05)
            k["vz"].append(rise[1])
            k["peak_vz"].append(rise[2])
            if rise[0] == "held" and dz.max() < 0.05:
                ends[end or "episode_ended"] += 1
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
    if args.classify:
        rises = sum(k["count"] for k in kinds.values())
        print(json.dumps({"classify": {
            "seed": args.seed,
            "episodes": n,
            "rose_2cm_count": rises,
            "kinds": [{
                "kind": name,
                "count": k["count"],
                "share": round(k["count"] / max(rises, 1), 4),
                "rose_5cm": k["rose_5cm"],
                "vz_at_rise_median": median(k["vz"]),
                "peak_vz_median": median(k["peak_vz"]),
            } for name, k in kinds.items()],
            "held_not_5cm_ended_by": ends,
        }}))


if __name__ == "__main__":
    main()
