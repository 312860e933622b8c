#!/usr/bin/env python3
"""Stable-Baselines3's DDPG + HER on a Gymnasium-Robotics Fetch env, in qmp's
cycles: the peer of qmp's HER runs in docs/results.md ("A peer on the same
work"). No SB3 code is changed; this only drives it.

    experiments/sb3_ddpg_her.py FetchPush-v4 --seed 0 --cycles 150 --out runs/sb3-push-ddpg-s0 [--stop-at 0.9]
    experiments/sb3_ddpg_her.py --resume runs/sb3-push-ddpg-s0 --cycles 150 [--stop-at 0.9]

A cycle is qmp's: 50 training episodes (one env, 50 steps each), 20
gradient steps after each episode (1,000 a cycle) at batch 256, then 100
test episodes with the deterministic policy. Hyperparameters are the HER
paper's where SB3 has them: HER "future" with k = 4, gamma 0.98, Polyak
0.95 (tau 0.05), learning rate 1e-3 for both networks, three hidden layers
of 256, Gaussian action noise 0.2, a 10^6 replay buffer, and the
observations normalised with running statistics clipped at 5
(`VecNormalize`). SB3's DDPG has no random-action epsilon and no action
penalty, so those two of the paper's settings are absent.

It writes DIR/progress.csv (cycle, episodes, env_steps, success_rate,
seconds: the cycle's wall-clock seconds, test episodes included) and
DIR/commands.txt, and a checkpoint (model, replay buffer, normaliser) every
--checkpoint-every cycles and at the end; after Ctrl-C or SIGTERM, --resume
goes on from the last checkpoint (later cycles are trained again). Needs the test extra of
python/pyproject.toml (stable-baselines3, torch, gymnasium-robotics,
mujoco). Torch runs on one thread.
"""

import argparse
import csv
import json
import os
import pathlib
import shutil
import signal
import sys
import time

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import torch
from stable_baselines3 import DDPG, HerReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

EPISODES = 50
UPDATES_PER_EPISODE = 20
TEST_EPISODES = 100
FIELDS = ["cycle", "episodes", "env_steps", "success_rate", "seconds"]


class Stop(Exception):
    """SIGTERM, raised where Ctrl-C would be."""


def parse():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("env", nargs="?", help="Gymnasium-Robotics id, e.g. FetchPush-v4")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cycles", type=int, required=True, help="the cycle to stop after")
    p.add_argument("--out", help="run directory of a new run")
    p.add_argument("--resume", help="run directory to go on with")
    p.add_argument("--stop-at", type=float, help="stop after the first cycle with this test success")
    p.add_argument("--checkpoint-every", type=int, default=10, metavar="N")
    a = p.parse_args()
    if (a.resume is None) == (a.out is None):
        p.error("give either ENV --out DIR (a new run) or --resume DIR")
    if a.resume is None and a.env is None:
        p.error("a new run needs ENV")
    if a.cycles < 1 or a.checkpoint_every < 1:
        p.error("--cycles and --checkpoint-every must be at least 1")
    if a.stop_at is not None and not 0.0 < a.stop_at <= 1.0:
        p.error("--stop-at must be a success rate in (0, 1]")
    return a


def make_model(env_id, seed, venv):
    n = venv.action_space.shape[0]
    return DDPG(
        "MultiInputPolicy",
        venv,
        learning_rate=1e-3,
        buffer_size=1_000_000,
        learning_starts=100,
        batch_size=256,
        tau=0.05,
        gamma=0.98,
        train_freq=(1, "episode"),
        gradient_steps=UPDATES_PER_EPISODE,
        action_noise=NormalActionNoise(np.zeros(n), 0.2 * np.ones(n)),
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        policy_kwargs=dict(net_arch=[256, 256, 256]),
        seed=seed,
        device="cpu",
        verbose=0,
    )


def test_success(model, norm, env_id, seed, cycle):
    """Test success over TEST_EPISODES episodes with seeds of their own per cycle."""
    env = gym.make(env_id)
    ok = 0
    base = 1_000_000 * (seed + 1) + TEST_EPISODES * cycle
    for i in range(TEST_EPISODES):
        obs, _ = env.reset(seed=base + i)
        done = False
        while not done:
            action, _ = model.predict(norm.normalize_obs(obs), deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        ok += bool(info["is_success"])
    env.close()
    return ok / TEST_EPISODES


def save(run, model, venv, cycle):
    """Writes the checkpoint beside the old one, then swaps them."""
    tmp = run / "checkpoint.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    model.save_replay_buffer(tmp / "replay.pkl")
    venv.save(tmp / "vecnormalize.pkl")
    (tmp / "state.json").write_text(json.dumps({"cycle": cycle}))
    old = run / "checkpoint"
    if old.exists():
        shutil.rmtree(old)
    tmp.rename(old)


def main():
    a = parse()
    gym.register_envs(gymnasium_robotics)
    torch.set_num_threads(1)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(Stop()))
    if a.resume:
        run = pathlib.Path(a.resume)
        meta = json.loads((run / "run.json").read_text())
        env_id, seed = meta["env"], meta["seed"]
        ck = run / "checkpoint"
        if not ck.exists():
            sys.exit(f"{run}: no checkpoint to resume from")
        done = json.loads((ck / "state.json").read_text())["cycle"]
        venv = VecNormalize.load(ck / "vecnormalize.pkl", DummyVecEnv([lambda: gym.make(env_id)]))
        model = DDPG.load(ck / "model.zip", env=venv, device="cpu")
        model.load_replay_buffer(ck / "replay.pkl")
        # Rows written after the checkpoint are trained again.
        with open(run / "progress.csv") as f:
            rows = [r for r in csv.DictReader(f) if int(r["cycle"]) <= done]
    else:
        run = pathlib.Path(a.out)
        if (run / "progress.csv").exists():
            sys.exit(f"{run} holds a run already: --resume it, or name another --out")
        run.mkdir(parents=True, exist_ok=True)
        env_id, seed, done, rows = a.env, a.seed, 0, []
        venv = VecNormalize(
            DummyVecEnv([lambda: gym.make(env_id)]), norm_obs=True, norm_reward=False, clip_obs=5.0
        )
        venv.seed(seed)
        model = make_model(env_id, seed, venv)
        import importlib.metadata as md

        versions = {p: md.version(p) for p in ("stable-baselines3", "torch", "gymnasium-robotics", "mujoco")}
        (run / "run.json").write_text(json.dumps({"env": env_id, "seed": seed, "versions": versions}, indent=1))
    with open(run / "commands.txt", "a") as f:
        f.write(" ".join([sys.executable, *sys.argv]) + "\n")
    steps = venv.get_attr("spec")[0].max_episode_steps
    with open(run / "progress.csv", "w", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        w.writeheader()
        w.writerows(rows)
    cycle = done
    try:
        while cycle < a.cycles:
            if rows and a.stop_at is not None and float(rows[-1]["success_rate"]) >= a.stop_at:
                break
            start = time.perf_counter()
            model.learn(EPISODES * steps, reset_num_timesteps=False)
            success = test_success(model, venv, env_id, seed, cycle + 1)
            cycle += 1
            row = {
                "cycle": cycle,
                "episodes": cycle * EPISODES,
                "env_steps": model.num_timesteps,
                "success_rate": f"{success:.4f}",
                "seconds": f"{time.perf_counter() - start:.3f}",
            }
            rows.append(row)
            with open(run / "progress.csv", "a", newline="") as f:
                csv.DictWriter(f, FIELDS).writerow(row)
            print(f"cycle {cycle}: success {success:.2f}, {row['seconds']} s", flush=True)
            if cycle % a.checkpoint_every == 0:
                save(run, model, venv, cycle)
    except (KeyboardInterrupt, Stop):
        # The networks are part-way through a cycle: the last checkpoint
        # stands, and --resume trains again the cycles after it.
        print(f"stopped in cycle {cycle + 1}: --resume goes on from the last checkpoint", file=sys.stderr)
        sys.exit(130)
    save(run, model, venv, cycle)
    print(json.dumps({"env": env_id, "seed": seed, "cycles": cycle, "success_rate": rows[-1]["success_rate"] if rows else None}))


if __name__ == "__main__":
    main()
