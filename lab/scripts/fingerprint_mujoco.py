"""The exploration fingerprint on MuJoCo's FetchPickAndPlace or FetchPush (Gymnasium-Robotics):
how often a behaviour touches, moves, lifts, holds or flings the block (push:
pushes it 5 or 10 cm, lets it coast, leaves it at the goal), and how fast the
block goes after the first touch. Our side is the Rust twin
`lab/examples/fingerprint.rs`, with the same episodes, rows and JSON;
`lab/scripts/fingerprint.py` runs both and prints the table of docs/sim.md.

Behaviours (per step):
  uniform       a ~ U(-1, 1)^4
  her:DIR       HER's behaviour policy (SPEC section 3) with the actor of the
                qmp policy directory DIR: with probability 0.3 a ~ U(-1, 1)^4,
                else clip(actor(o, g) + N(0, 0.2), -1, 1). The observation
                layout is the same in both simulators, so one file acts in both.

Per episode (50 steps, `reset(seed=first + i)`), from the observations alone:
block b_t = o[3:6], its velocity (o[14:17] + o[20:23]) / dt; rises are from
the first observation's height b_0.z (the resting block).
  touched    |b_t - b_0| >= 3 mm at some step
  moved      |(b_t - b_0).xy| >= 1 cm
  rose_2/5/10cm   b_t.z - b_0.z >= 2 / 5 / 10 cm
  held       >= 2 cm up for 5 or more consecutive steps (a carried block;
             a knocked one falls back within about 4 steps)
  flung      rose 2 cm, not held
  touch speed     the block's top speed over the first touching step and the
             3 after it (touched episodes): a histogram in 1 cm/s bins
With --task push (FetchPush, fingers closed) the rows after moved are:
  moved_5cm/10cm  |(b_t - b_0).xy| >= 5 / 10 cm at some step
  coasted_1cm/3cm the block's horizontal path over free steps (the gripper
             farther than 9 cm from the block at both ends of the step, too
             far for any part of it to touch, and the block on the table: no
             more than 2 cm below b_0.z at both ends) sums to 1 / 3 cm: how
             far a pushed block slides on by itself
  fell_off   b_t.z - b_0.z <= -10 cm at some step: pushed off the table
  at_goal    the block within 5 cm of the goal at the last step (success)

    venv/bin/python lab/scripts/fingerprint_mujoco.py --behaviour uniform --episodes 20000 --workers 2
    venv/bin/python lab/scripts/fingerprint_mujoco.py --task push --behaviour uniform --episodes 5000
Prints one JSON line. Setup (pinned; gymnasium-robotics 1.4.2 breaks on mujoco >= 3.12):
    python3 -m venv venv && venv/bin/pip install gymnasium-robotics==1.4.2 mujoco==3.3.7 numpy safetensors
"""
import argparse
import json
import multiprocessing as mp
import os
import time
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")
warnings.filterwarnings("ignore")

import numpy as np

ENV_IDS = {"pick-and-place": "FetchPickAndPlace-v4", "push": "FetchPush-v4"}
TOUCH, MOVED = 0.003, 0.01
PUSHES = (0.05, 0.10)
COASTS = (0.01, 0.03)
FREE = 0.09
GOAL = 0.05
ON_TABLE, FELL = -0.02, -0.10
RISES = (0.02, 0.05, 0.10)
HELD_STEPS = 5
RANDOM_EPS, NOISE_EPS = 0.3, 0.2
SPEED_BIN, SPEED_BINS = 0.01, 1000
ROWS = {
    "pick-and-place": ["touched", "moved", "rose_2cm", "rose_5cm", "rose_10cm", "held", "flung"],
    "push": ["touched", "moved", "moved_5cm", "moved_10cm", "coasted_1cm", "coasted_3cm", "fell_off", "at_goal"],
}


class Actor:
    """A qmp policy's actor in numpy (as bench/read_policy.py reads it)."""

    def __init__(self, d):
        from safetensors.numpy import load_file

        self.t = load_file(f"{d}/policy.safetensors")
        self.meta = json.load(open(f"{d}/policy.json"))
        assert self.meta["obs_dim"] == 25, f"{d}: a policy for 25-number observations"
        self.layers = len(self.meta["hidden"]) + 1

    def __call__(self, obs, goal):
        t = self.t
        x = np.concatenate([
            np.clip((obs - t["norm.obs.mean"]) / t["norm.obs.std"], -5, 5),
            np.clip((goal - t["norm.goal.mean"]) / t["norm.goal.std"], -5, 5),
        ]).astype(np.float32)
        for i in range(self.layers):
            x = x @ t[f"actor.{i}.w"] + t[f"actor.{i}.b"]
            x = np.maximum(x, 0) if i < self.layers - 1 else np.tanh(x)
        return x


def behaviour_action(actor, rng, o):
    """One step's action: uniform (no actor, or with probability RANDOM_EPS), else the actor plus noise."""
    if actor is None or rng.random() < RANDOM_EPS:
        a = rng.uniform(-1, 1, 4)
    else:
        a = np.clip(actor(o["observation"], o["desired_goal"]) + rng.normal(0, NOISE_EPS, 4), -1, 1)
    return a.astype(np.float32)


def episode_rows(task, obs, goal, dt):
    """The rows of one episode's observations (steps + 1 of them) and final
    goal: flags and the touch speed."""
    b = np.array([o[3:6] for o in obs])
    v = np.array([(o[14:17] + o[20:23]) / dt for o in obs])
    d = b - b[0]
    disp = np.linalg.norm(d, axis=1)
    horizontal = np.linalg.norm(d[:, :2], axis=1)
    up = d[:, 2]
    f = {
        "touched": bool((disp >= TOUCH).any()),
        "moved": bool((horizontal >= MOVED).any()),
    }
    speed = None
    if f["touched"]:
        t = int(np.argmax(disp >= TOUCH))
        speed = float(np.linalg.norm(v[t:t + 4], axis=1).max())
    if task == "push":
        for r in PUSHES:
            f[f"moved_{round(r * 100)}cm"] = bool((horizontal >= r).any())
        gap = np.linalg.norm(np.array([o[6:9] for o in obs]), axis=1)
        on = up > ON_TABLE
        free = (gap[:-1] > FREE) & (gap[1:] > FREE) & on[:-1] & on[1:]
        coast = float(np.linalg.norm(np.diff(b[:, :2], axis=0), axis=1)[free].sum())
        for r in COASTS:
            f[f"coasted_{round(r * 100)}cm"] = coast >= r
        f["fell_off"] = bool((up <= FELL).any())
        f["at_goal"] = bool(np.linalg.norm(b[-1] - goal) < GOAL)
        return f, speed
    for r in RISES:
        f[f"rose_{round(r * 100)}cm"] = bool((up >= r).any())
    run = best = 0
    for z in up:
        run = run + 1 if z >= RISES[0] else 0
        best = max(best, run)
    f["held"] = best >= HELD_STEPS
    f["flung"] = f["rose_2cm"] and not f["held"]
    return f, speed


def work(job):
    task, behaviour, first, count, seed = job
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make(ENV_IDS[task])
    dt = env.unwrapped.dt
    actor = Actor(behaviour[4:]) if behaviour.startswith("her:") else None
    counts = dict.fromkeys(ROWS[task], 0)
    hist = [0] * SPEED_BINS
    steps = 0
    for i in range(first, first + count):
        rng = np.random.default_rng([seed, i])
        o, _ = env.reset(seed=seed + i)
        obs = [o["observation"].copy()]
        done = False
        while not done:
            o, _, term, trunc, _ = env.step(behaviour_action(actor, rng, o))
            obs.append(o["observation"].copy())
            steps += 1
            done = term or trunc
        f, speed = episode_rows(task, obs, o["desired_goal"], dt)
        for k in ROWS[task]:
            counts[k] += f[k]
        if speed is not None:
            hist[min(int(speed / SPEED_BIN), SPEED_BINS - 1)] += 1
    return counts, hist, steps


def versions():
    from importlib.metadata import version

    return {p: version(p) for p in ["gymnasium", "gymnasium-robotics", "mujoco", "numpy"]}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="pick-and-place", choices=sorted(ENV_IDS))
    p.add_argument("--behaviour", default="uniform", help="uniform or her:POLICY_DIR")
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--first", type=int, default=0, help="first episode index (to add episodes to a run)")
    p.add_argument("--seed", type=int, default=10000, help="episode i resets with seed + i")
    p.add_argument("--workers", type=int, default=os.cpu_count())
    args = p.parse_args()
    if not (args.behaviour == "uniform" or args.behaviour.startswith("her:")):
        p.error("--behaviour: uniform or her:POLICY_DIR")
    if args.behaviour.startswith("her:"):
        Actor(args.behaviour[4:])  # a bad directory fails here, not in a worker
    chunk = max(1, -(-args.episodes // (args.workers * 4)))
    jobs = [(args.task, args.behaviour, s, min(chunk, args.first + args.episodes - s), args.seed)
            for s in range(args.first, args.first + args.episodes, chunk)]
    start = time.time()
    with mp.get_context("spawn").Pool(args.workers) as pool:
        parts = pool.map(work, jobs)
    counts = dict.fromkeys(ROWS[args.task], 0)
    hist = [0] * SPEED_BINS
    steps = 0
    for c, h, s in parts:
        for k in ROWS[args.task]:
            counts[k] += c[k]
        hist = [a + b for a, b in zip(hist, h)]
        steps += s
    print(json.dumps({
        "sim": "mujoco", "task": args.task, "env_id": ENV_IDS[args.task], "versions": versions(), "behaviour": args.behaviour,
        "episodes": args.episodes, "first": args.first, "seed": args.seed, "counts": counts,
        "touch_speed_hist": {"bin_m_per_s": SPEED_BIN, "counts": hist},
        "env_steps": steps, "seconds": round(time.time() - start, 1),
    }))


if __name__ == "__main__":
    main()
