"""One policy file acts in both simulators: ours and Gymnasium-Robotics' MuJoCo Fetch.

The observations have the same layout and units in both (SPEC section 2), so
a policy trained in one succeeds in the other. Checked both ways:

- the shipped primitives, and a push policy trained by ``qmp train`` (the
  directory in $QMP_PUSH_POLICY, which python/ci.sh trains and exports;
  skipped without it), on MuJoCo's FetchReach, FetchPush and
  FetchPickAndPlace, within 5 points of their success here with the
  default physics, calibrated to MuJoCo (the original physics' figures
  are printed beside them);
- Stable-Baselines3's SAC + HER trained on MuJoCo's FetchReach, here;
- the fields themselves: in both simulators, over random episodes, each
  field relates to the others as SPEC defines it (relative position,
  velocities as displacement per step), so a field that moves or changes
  units in ours fails here before any policy does.

Needs gymnasium-robotics and mujoco (the test extra pins them); skipped
without them.
"""

import os

import gymnasium as gym
import numpy as np
import pytest

import qmp_fetch

gymnasium_robotics = pytest.importorskip("gymnasium_robotics")
gym.register_envs(gymnasium_robotics)

EPISODES = 200
FIRST_SEED = 10_000
TOLERANCE = 0.05
PAIRS = {
    "reach": ("qmp/FetchReach-v0", "FetchReach-v4"),
    "push": ("qmp/FetchPush-v0", "FetchPush-v4"),
    "pick-and-place": ("qmp/FetchPickAndPlace-v0", "FetchPickAndPlace-v4"),
}


def success_rate(env_id, act, episodes=EPISODES, seed=FIRST_SEED, **kwargs):
    """Success at the last step over episodes seeded seed, seed + 1, ..."""
    env = gym.make(env_id, **kwargs)
    ok = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        truncated = terminated = False
        while not (truncated or terminated):
            obs, _, terminated, truncated, info = env.step(act(obs))
        ok += info["is_success"] == 1.0
    env.close()
    return ok / episodes


def both(task, act, episodes=EPISODES):
    """Success here with the default physics (calibrated-floor), in MuJoCo, and
    here with the original physics (printed, not judged: docs/sim.md says by
    how much it differs)."""
    ours, theirs = PAIRS[task]
    here = success_rate(ours, act, episodes)
    original = success_rate(ours, act, episodes, physics="original")
    mujoco = success_rate(theirs, act, episodes)
    print(f"{task}: {here:.3f} here (default physics), {mujoco:.3f} in MuJoCo, {original:.3f} here (original)")
    return here, mujoco


@pytest.mark.parametrize("name", ["reach", "pick-and-place"])
def test_shipped_primitives_succeed_in_mujoco_as_here(name):
    policy = qmp_fetch.primitive(name)
    here, mujoco = both(name, policy.act)
    assert abs(here - mujoco) <= TOLERANCE, f"{name}: {here} here, {mujoco} in MuJoCo"


def test_a_push_policy_trained_here_succeeds_in_mujoco():
    path = os.environ.get("QMP_PUSH_POLICY")
    if not path:
        pytest.skip("QMP_PUSH_POLICY names no policy directory (python/ci.sh trains one)")
    policy = qmp_fetch.load_primitive(path)
    here, mujoco = both("push", policy.act, episodes=500)
    assert here >= 0.6, f"the push policy hardly works here ({here}): trained too briefly?"
    assert abs(here - mujoco) <= TOLERANCE, f"push: {here} here, {mujoco} in MuJoCo"


def test_a_policy_trained_in_mujoco_succeeds_here():
    pytest.importorskip("torch")
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    import torch

    torch.set_num_threads(1)
    env = VecNormalize(DummyVecEnv([lambda: gym.make("FetchReach-v4")]), norm_reward=False)
    model = SAC(
        "MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        learning_starts=1000, gamma=0.95, learning_rate=1e-3, batch_size=256,
        policy_kwargs=dict(net_arch=[64, 64], n_critics=1), seed=0, device="cpu",
    )
    model.learn(4000)

    def act(obs):
        return model.predict(env.normalize_obs(obs), deterministic=True)[0]

    mujoco = success_rate("FetchReach-v4", act, 100)
    here = success_rate("qmp/FetchReach-v0", act, 100)
    print(f"SB3 SAC+HER trained on MuJoCo's FetchReach-v4: {mujoco:.2f} there, {here:.2f} here")
    assert mujoco >= 0.9, f"SB3 did not learn FetchReach-v4 ({mujoco})"
    assert abs(here - mujoco) <= TOLERANCE


def assert_per_step(vel, pos, name, min_fit=0.9):
    """`vel` is `pos`'s displacement per step: in ours exactly (finite
    differences), in MuJoCo as its instantaneous velocity times dt, which
    differs from the step's mean; so the check is a regression through 0
    of `vel` on the displacement: slope 0.5-2 and a tight fit. Metres per
    second would give a slope of 25, another field no fit."""
    d, v = np.diff(pos, axis=0).ravel(), vel[1:].ravel()
    slope = float(d @ v / (d @ d))
    fit = float(np.corrcoef(d, v)[0, 1])
    assert 0.5 < slope < 2 and fit > min_fit, f"{name}: slope {slope:.2f}, correlation {fit:.2f} to the displacement per step"


def random_trace(env_id, seed, steps=50):
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs["observation"].astype(np.float64)]
    dt = 0.04
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        trace.append(obs["observation"].astype(np.float64))
    return np.array(trace), dt


@pytest.mark.parametrize("env_id", ["qmp/FetchPickAndPlace-v0", "FetchPickAndPlace-v4"])
def test_block_task_fields_mean_what_spec_says(env_id):
    """SPEC's 25 numbers: the relations hold in both simulators, to the same tolerance."""
    for seed in range(3):
        o, _ = random_trace(env_id, seed)
        grip, block, rel = o[:, 0:3], o[:, 3:6], o[:, 6:9]
        fingers, grip_vel, finger_vel = o[:, 9:11], o[:, 20:23], o[:, 23:25]
        np.testing.assert_allclose(rel, block - grip, atol=1e-5, err_msg="block_rel_pos = block - grip")
        # Velocities are displacement per step (velocity times dt).
        assert_per_step(grip_vel, grip, "grip_velp")
        # MuJoCo's finger servos move in jerks within a step (slope up to 1.4, correlation 0.79).
        assert_per_step(finger_vel, fingers, "finger_vel", min_fit=0.6)
        # MuJoCo's soft joint limits let a finger overshoot 0.05 by up to 4 mm.
        assert ((fingers > -0.002) & (fingers < 0.056)).all(), "finger positions: metres of joint travel, 0-0.05"
        assert abs(block[0, 2] - 0.425) < 0.002, "a resting block's centre at 0.425 m"
        # The block's velocity relative to the gripper, per step: about its displacement less the gripper's.
        moved = np.linalg.norm(np.diff(block, axis=0), axis=1) > 1e-3
        if moved.any():
            rel_vel = o[1:, 14:17]
            ratio = np.linalg.norm(rel_vel[moved] + grip_vel[1:][moved], axis=1) / np.linalg.norm(
                np.diff(block, axis=0)[moved], axis=1)
            assert 0.2 < np.median(ratio) < 5, f"block_velp: not a displacement per step ({np.median(ratio)})"


@pytest.mark.parametrize("env_id", ["qmp/FetchReach-v0", "FetchReach-v4"])
def test_reach_fields_mean_what_spec_says(env_id):
    o, _ = random_trace(env_id, 0)
    grip, fingers, grip_vel = o[:, 0:3], o[:, 3:5], o[:, 5:8]
    assert_per_step(grip_vel, grip, "grip_velp")
    assert ((fingers > -0.002) & (fingers < 0.056)).all()
