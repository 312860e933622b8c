"""The native vector environment agrees with single environments on the same seeds."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import qmp_fetch


def run(envs, steps, seed):
    """Observations, rewards, ends and successes of a random-action run, as one byte string."""
    rng = np.random.default_rng(seed)
    obs, _ = envs.reset(seed=seed)
    out = [np.concatenate([obs[k].ravel() for k in sorted(obs)]).tobytes()]
    for _ in range(steps):
        obs, r, term, trunc, info = envs.step(rng.uniform(-1, 1, size=(envs.num_envs, 4)).astype(np.float32))
        out.append(np.concatenate([obs[k].ravel() for k in sorted(obs)]).tobytes())
        success = np.asarray(info.get("is_success", np.zeros(envs.num_envs)), np.float32)
        reported = info.get("_is_success", np.zeros(envs.num_envs, bool))
        out += [np.asarray(r, np.float32).tobytes(), term.tobytes(), trunc.tobytes(), success.tobytes(),
                reported.tobytes()]
    return b"".join(out)


@pytest.mark.parametrize("env_id", ["qmp/FetchReach-v0", "qmp/FetchPickAndThrow-v0"])
def test_vector_env_matches_sync_vector_env_of_single_envs(env_id):
    # Long enough for two autoresets on Reach (50 steps an episode).
    native = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    single = gym.make_vec(env_id, num_envs=3, vectorization_mode="sync")
    assert isinstance(native.unwrapped, qmp_fetch.FetchVectorEnv)
    assert native.metadata["autoreset_mode"] == single.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert native.observation_space == single.observation_space
    assert native.action_space == single.action_space
    assert run(native, 130, seed=5) == run(single, 130, seed=5)


def test_threads_give_the_same_batch():
    one = qmp_fetch.FetchVectorEnv(7, task="push", num_threads=1)
    two = qmp_fetch.FetchVectorEnv(7, task="push", num_threads=2)
    assert two.num_threads == 2
    assert run(one, 60, seed=9) == run(two, 60, seed=9)


def test_episodes_end_and_restart():
    envs = qmp_fetch.FetchVectorEnv(2, task="reach", max_episode_steps=5)
    first, _ = envs.reset(seed=[10, 20])
    single = qmp_fetch.FetchEnv("reach")
    assert (first["desired_goal"][1] == single.reset(seed=20)[0]["desired_goal"]).all()
    for t in range(5):
        _, _, term, trunc, _ = envs.step(np.zeros((2, 4)))
        assert not term.any() and trunc.all() == (t == 4)
    obs, reward, term, trunc, info = envs.step(np.zeros((2, 4)))
    # The next step starts new episodes: reward 0, nothing ended, new goals.
    assert (reward == 0).all() and not term.any() and not trunc.any()
    assert (obs["desired_goal"] != first["desired_goal"]).any(axis=1).all()


def test_partial_reset_with_a_mask():
    envs = qmp_fetch.FetchVectorEnv(3, task="push")
    before, _ = envs.reset(seed=0)
    after, _ = envs.reset(seed=100, options={"reset_mask": np.array([False, True, False])})
    assert (after["desired_goal"][[0, 2]] == before["desired_goal"][[0, 2]]).all()
    assert (after["desired_goal"][1] == qmp_fetch.FetchEnv("push").reset(seed=101)[0]["desired_goal"]).all()


def test_vector_rewards_are_compute_reward():
    envs = qmp_fetch.FetchVectorEnv(16, task="pick-and-place")
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs, r, _, _, info = envs.step(rng.uniform(-1, 1, (16, 4)))
        assert (r == envs.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)).all()
