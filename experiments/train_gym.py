#!/usr/bin/env python3
"""`qmp train` for a Gymnasium env: the plan's runs whose task is a
Gymnasium id (FetchPickAndPlace-v4, qmp/FetchPush-v0), trained with
qmp_fetch.train (python/README.md). experiments/run.sh calls it:

    experiments/train_gym.py ENV --method M --seed S --cycles C --out DIR [--set K=V]... [--stop-at X]
    experiments/train_gym.py --resume DIR --cycles C [--stop-at X]

Needs the qmp_fetch package (python/ci.sh builds it) and, for MuJoCo's
Fetch, gymnasium-robotics and mujoco (its test extra)."""

import argparse
import sys

import gymnasium as gym
import qmp_fetch

p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
p.add_argument("env", nargs="?", help="Gymnasium id of the env")
p.add_argument("--method")
p.add_argument("--seed", type=int, default=0)
p.add_argument("--cycles", type=int)
p.add_argument("--out")
p.add_argument("--resume")
p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
p.add_argument("--stop-at", type=float)
a = p.parse_args()
if a.resume is None and a.env is None:
    p.error("name an env, or --resume DIR")
env = a.env
if a.resume is not None:
    import json
    import pathlib

    env = json.loads((pathlib.Path(a.resume) / "run.json").read_text())["env"]["id"]
if not env.startswith("qmp/"):
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
# Envs of the lab's controlled comparisons, registered by their module.
LAB_ENVS = {"FetchPickObstacle-v0": "lab/scripts/mujoco_pick_obstacle.py"}
if env in LAB_ENVS:
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parent.parent / LAB_ENVS[env]
    spec = importlib.util.spec_from_file_location("lab_env", path)
    spec.loader.exec_module(importlib.util.module_from_spec(spec))
r = qmp_fetch.train(
    env,
    method=None if a.resume else a.method,
    seed=a.seed,
    cycles=a.cycles,
    out=None if a.resume else a.out,
    resume=a.resume,
    set=None if a.resume else a.set,
    stop_at=a.stop_at,
)
print(r)
sys.exit(0)
