"""Experts and primitives from Python: the same numbers as the Rust CLI."""

import json
import os
import pathlib
import subprocess

import gymnasium as gym
import numpy as np
import pytest

import qmp_fetch

REPO = pathlib.Path(__file__).resolve().parents[2]
EPISODES = 100
FIRST_SEED = 0


def qmp_cli():
    """The `qmp` binary: $QMP_BIN (ci.sh sets it), else the usual build locations."""
    if os.environ.get("QMP_BIN"):
        return os.environ["QMP_BIN"]
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    found = target / "release" / "qmp"
    if not found.exists():
        pytest.skip("no qmp binary: build it with `cargo build --release --bin qmp` or set QMP_BIN")
    return str(found)


def python_success_rate(task, episodes, seed, **kwargs):
    """The CLI's `qmp expert` loop through Gymnasium: episode i has seed seed + i, success at the last step."""
    env = gym.make(qmp_fetch.ENV_IDS[task], **kwargs)
    policy = qmp_fetch.expert(task)
    ok = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        truncated = False
        while not truncated:
            obs, _, _, truncated, info = env.step(policy.act(obs))
        ok += info["is_success"] == 1.0
    return ok / episodes


@pytest.mark.parametrize("task", list(qmp_fetch.ENV_IDS))
def test_expert_success_equals_the_cli(task):
    out = subprocess.run(
        [qmp_cli(), "expert", task, "--episodes", str(EPISODES), "--seed", str(FIRST_SEED)],
        check=True, capture_output=True, text=True,
    )
    cli = json.loads(out.stdout.strip().splitlines()[-1])
    assert cli["episodes"] == EPISODES
    assert python_success_rate(task, EPISODES, FIRST_SEED) == cli["success_rate"]


# SPEC's bars for the scripted experts.
BARS = {"reach": 0.99, "push": 0.90, "pick-and-place": 0.95, "pick-obstacle": 0.90, "pick-and-throw": 0.40}


@pytest.mark.parametrize("task", list(qmp_fetch.ENV_IDS))
def test_experts_hold_their_bars_in_the_default_physics(task):
    """The calibration's constraint (docs/sim.md), on its held-out seeds 900000 on."""
    rate = python_success_rate(task, EPISODES, 900_000)
    assert rate >= BARS[task], f"{task} expert: {rate} with the default physics, bar {BARS[task]}"


def test_expert_acts_on_batches_as_on_rows():
    envs = qmp_fetch.FetchVectorEnv(4, task="pick-and-place")
    obs, _ = envs.reset(seed=3)
    expert = qmp_fetch.expert("pick-and-place")
    batch = expert.act(obs)
    assert batch.shape == (4, 4) and batch.dtype == np.float32
    for i in range(4):
        assert (expert.act({k: v[i] for k, v in obs.items()}) == batch[i]).all()


def test_shipped_primitives_load_and_solve_their_task():
    assert qmp_fetch.shipped_primitives() == ["reach", "pick-and-place", "pick-obstacle"]
    reach = qmp_fetch.primitive("reach")
    assert (reach.task, reach.trained_on) == ("reach", "reach")
    env = gym.make("qmp/FetchReach-v0")
    ok = 0
    for s in range(20):
        obs, _ = env.reset(seed=1_000_000 + s)
        truncated = False
        while not truncated:
            a = reach.act(obs)
            assert a.shape == (4,) and np.abs(a).max() <= 1.0
            obs, _, _, truncated, info = env.step(a)
        ok += info["is_success"]
    # Its manifest: 1.0 over 100 episodes from seed 1,000,000.
    assert ok >= 19


def test_loaded_primitive_is_the_shipped_one():
    obs, _ = gym.make("qmp/FetchPickAndPlace-v0").reset(seed=4)
    shipped = qmp_fetch.primitive("pick-and-place").act(obs)
    loaded = qmp_fetch.load_primitive(REPO / "primitives" / "pick-and-place").act(obs)
    assert (shipped == loaded).all()


def test_primitive_reads_another_tasks_observation():
    """The reach primitive on push reads push's gripper fields, as QMP's primitives do."""
    push, _ = gym.make("qmp/FetchPush-v0").reset(seed=2)
    o = push["observation"]
    # Reach observes grip_pos(3), finger_pos(2), grip_velp(3), finger_vel(2); push has them at 0, 9, 20, 23.
    as_reach = {"observation": np.concatenate([o[0:3], o[9:11], o[20:23], o[23:25]]),
                "desired_goal": push["desired_goal"]}
    on_push = qmp_fetch.primitive("reach", task="push")
    assert on_push.task == "push"
    assert (on_push.act(push) == qmp_fetch.primitive("reach").act(as_reach)).all()
