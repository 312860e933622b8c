"""The single environments: Gymnasium's checker, goal-env methods, seeding, rendering."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import qmp_fetch

IDS = list(qmp_fetch.ENV_IDS.values())
EPISODE_LEN = {"reach": 50, "push": 50, "pick-and-place": 50, "pick-obstacle": 120, "pick-and-throw": 100}


def actions(seed, n):
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 4)).astype(np.float32)


def flat(obs):
    return np.concatenate([obs["observation"], obs["achieved_goal"], obs["desired_goal"]])


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_gymnasium_env_checker_passes(env_id, render_mode):
    env = gym.make(env_id, render_mode=render_mode)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # Gymnasium-Robotics' Fetch tasks give the same two warnings: their observation bounds are infinite too.
    others = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert others == []


def test_the_five_tasks_are_registered_with_their_lengths():
    for task, env_id in qmp_fetch.ENV_IDS.items():
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == EPISODE_LEN[task]
        assert gym.make(env_id).unwrapped.task == task
    assert gym.make("qmp_fetch:qmp/FetchReach-v0").unwrapped.task == "reach"


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode(env_id):
    acts = actions(1, 60)

    def run(seed):
        env = gym.make(env_id)
        obs, _ = env.reset(seed=seed)
        trace = [flat(obs)]
        for a in acts:
            obs, reward, *_ = env.step(a)
            trace.append(np.append(flat(obs), reward))
        return np.concatenate(trace)

    first = run(3)
    assert first.tobytes() == run(3).tobytes()
    assert first.tobytes() != run(4).tobytes()


def test_the_physics_preset_changes_the_contacts_not_the_goal():
    acts = actions(2, 50)

    def run(**kwargs):
        env = gym.make("qmp/FetchPickAndPlace-v0", **kwargs)
        start, _ = env.reset(seed=5)
        trace = [flat(start)]
        for a in acts:
            obs, *_ = env.step(a)
            trace.append(flat(obs))
        return flat(start), np.concatenate(trace)

    start, default = run()
    orig_start, original = run(physics="original")
    assert start[-3:].tobytes() == orig_start[-3:].tobytes()
    assert default.tobytes() == run(physics="calibrated-floor")[1].tobytes()
    assert default.tobytes() != run(physics="calibrated")[1].tobytes()
    assert default.tobytes() != original.tobytes()
    with pytest.raises(ValueError, match="calibrated"):
        gym.make("qmp/FetchPush-v0", physics="mujoco")
    with pytest.raises(ValueError, match="calibrated"):
        qmp_fetch.FetchVectorEnv(2, "push", physics="mujoco")


def test_unseeded_resets_follow_the_seeded_one():
    def episodes(env):
        first = flat(env.reset(seed=11)[0])
        return [first] + [flat(env.reset()[0]) for _ in range(3)]

    a, b = episodes(gym.make("qmp/FetchPush-v0")), episodes(gym.make("qmp/FetchPush-v0"))
    assert all((x == y).all() for x, y in zip(a, b))
    assert len({x.tobytes() for x in a}) == 4, "every reset starts a new episode"


def test_reward_is_compute_reward_and_success_is_the_info():
    env = gym.make("qmp/FetchReach-v0")
    obs, _ = env.reset(seed=0)
    goal = obs["desired_goal"]
    rewards = []
    for _ in range(50):
        grip = obs["observation"][:3]
        # Head for the goal, so that the episode ends in success.
        obs, reward, terminated, truncated, info = env.step(np.clip((goal - grip) / 0.05, -1, 1).tolist() + [0.0])
        assert reward == env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert info["is_success"] == float(reward == 0.0)
        assert env.unwrapped.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info) is False
        assert env.unwrapped.compute_truncated(obs["achieved_goal"], obs["desired_goal"], info) is False
        rewards.append(reward)
    assert truncated and not terminated
    assert rewards[0] == -1.0 and rewards[-1] == 0.0


def test_compute_reward_is_vectorised():
    env = gym.make("qmp/FetchPush-v0").unwrapped
    rng = np.random.default_rng(0)
    achieved = rng.uniform(1.2, 1.4, size=(1000, 3)).astype(np.float32)
    desired = achieved + rng.uniform(-0.06, 0.06, size=(1000, 3)).astype(np.float32)
    r = env.compute_reward(achieved, desired, [{}] * 1000)
    assert r.shape == (1000,) and r.dtype == np.float32
    d = np.linalg.norm(achieved.astype(np.float64) - desired, axis=-1)
    clear = np.abs(d - 0.05) > 1e-6
    assert (r[clear] == -(d[clear] > 0.05).astype(np.float32)).all()
    assert 0 < (r == 0).sum() < 1000
    assert env.compute_reward(achieved[0], achieved[0], {}) == 0.0


def test_time_limit_truncates_at_the_task_length():
    for task, env_id in qmp_fetch.ENV_IDS.items():
        env = gym.make(env_id)
        env.reset(seed=0)
        ends = [env.step(np.zeros(4, np.float32))[3] for _ in range(EPISODE_LEN[task])]
        assert ends[-1] and not any(ends[:-1]), task


def test_render_draws_the_episode():
    env = gym.make("qmp/FetchPickAndPlace-v0", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (260, 640, 3) and first.dtype == np.uint8
    for _ in range(5):
        env.step(np.array([1.0, 0.0, 0.5, 0.0], np.float32))
    later = env.render()
    assert (later != first).any(), "the gripper moved"
    env.reset(seed=0)
    assert (env.render() == first).all(), "a reset starts a fresh drawing"
    # The block's orange is in the picture.
    assert (first.reshape(-1, 3) == [255, 140, 0]).all(axis=1).any()


def test_render_without_a_render_mode_returns_none():
    env = qmp_fetch.FetchEnv("reach")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_observations_are_float32_in_their_spaces():
    env = gym.make("qmp/FetchPickAndThrow-v0")
    obs, _ = env.reset(seed=2)
    assert env.observation_space.contains(obs)
    assert {k: v.shape for k, v in obs.items()} == {"observation": (25,), "achieved_goal": (3,), "desired_goal": (3,)}
    obs, *_ = env.step(env.action_space.sample())
    assert all(v.dtype == np.float32 for v in obs.values())
    reach = gym.make("qmp/FetchReach-v0")
    assert reach.reset(seed=0)[0]["observation"].shape == (10,)
