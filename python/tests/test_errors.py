"""Bad input raises a Python exception that names the argument, and changes nothing."""

import gymnasium as gym
import numpy as np
import pytest

import qmp_fetch


@pytest.fixture
def env():
    e = gym.make("qmp/FetchPush-v0")
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("action", [np.zeros(3), np.zeros(5), np.zeros((2, 2)), [0.0, 0.0, 0.0], 0.5])
def test_wrong_action_shape(env, action):
    with pytest.raises(ValueError, match=r"action must have shape \(4,\)"):
        env.step(action)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action(env, bad):
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([0.0, bad, 0.0, 0.0]))


def test_action_that_is_not_numbers(env):
    with pytest.raises(TypeError, match="action"):
        env.step(["a", "b", "c", "d"])
    with pytest.raises(TypeError, match="action"):
        env.step({"x": 1})


def test_a_refused_action_leaves_the_episode_unchanged(env):
    clean = gym.make("qmp/FetchPush-v0")
    clean.reset(seed=0)
    for bad in (np.full(4, np.nan), np.zeros(3)):
        with pytest.raises(ValueError):
            env.step(bad)
    a = np.array([0.3, -0.2, 0.1, 0.0], np.float32)
    assert all((x == y).all() for x, y in zip(env.step(a)[0].values(), clean.step(a)[0].values()))


@pytest.mark.parametrize("make", [
    lambda: qmp_fetch.FetchEnv("pushh"),
    lambda: gym.make("qmp/FetchPush-v0", task="pick"),
    lambda: qmp_fetch.FetchVectorEnv(2, task="throw"),
    lambda: qmp_fetch.expert("nope"),
    lambda: qmp_fetch.primitive("reach", task="reach-far"),
])
def test_unknown_task(make):
    with pytest.raises(ValueError, match="task.*expected one of reach, push, pick-and-place"):
        make()


def test_task_that_is_not_a_string():
    with pytest.raises(TypeError, match="task"):
        qmp_fetch.FetchEnv(3)


@pytest.mark.parametrize("seed, error", [("7", TypeError), (1.5, TypeError), (True, TypeError), (-1, ValueError),
                                         (2**64, ValueError)])
def test_bad_seed(env, seed, error):
    with pytest.raises(error, match="seed"):
        env.reset(seed=seed)


def test_numpy_and_large_seeds_are_seeds(env):
    a = env.reset(seed=np.int64(5))[0]["desired_goal"]
    assert (a == env.reset(seed=5)[0]["desired_goal"]).all()
    env.reset(seed=2**64 - 1)


def test_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        qmp_fetch.FetchEnv("push", render_mode="human")


def test_step_before_reset():
    with pytest.raises(gym.error.ResetNeeded):
        gym.make("qmp/FetchPush-v0").step(np.zeros(4))
    with pytest.raises(RuntimeError, match="reset"):
        qmp_fetch.FetchEnv("push").step(np.zeros(4))


def test_vector_env_arguments():
    envs = qmp_fetch.FetchVectorEnv(3, task="reach")
    with pytest.raises(gym.error.ResetNeeded):
        envs.step(np.zeros((3, 4)))
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 4\)"):
        envs.step(np.zeros((2, 4)))
    bad = np.zeros((3, 4))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="actions: row 2"):
        envs.step(bad)
    with pytest.raises(ValueError, match="seed: 2 seeds for 3"):
        envs.reset(seed=[1, 2])
    with pytest.raises(TypeError, match="seed"):
        envs.reset(seed="x")
    for kwargs in ({"num_envs": 0}, {"num_envs": 2, "num_threads": 0}, {"num_envs": 2, "max_episode_steps": 0}):
        with pytest.raises(ValueError, match=next(iter(k for k in kwargs if kwargs[k] == 0))):
            qmp_fetch.FetchVectorEnv(task="reach", **kwargs)


def test_policy_arguments():
    obs = gym.make("qmp/FetchReach-v0").reset(seed=0)[0]
    with pytest.raises(ValueError, match="name: no shipped primitive `grab`"):
        qmp_fetch.primitive("grab")
    with pytest.raises(ValueError, match="task: the policy .* reads `block_pos`"):
        qmp_fetch.primitive("pick-and-place", task="reach")
    with pytest.raises(OSError, match="path"):
        qmp_fetch.load_primitive("/nonexistent/policy-dir")
    with pytest.raises(ValueError, match=r"obs\['observation'\] must have shape \(25,\)"):
        qmp_fetch.expert("push").act(obs)
    with pytest.raises(TypeError, match="obs must be a goal-env observation"):
        qmp_fetch.expert("reach").act(obs["observation"])
    with pytest.raises(ValueError, match=r"obs\['desired_goal'\]"):
        qmp_fetch.expert("reach").act({"observation": obs["observation"], "desired_goal": np.zeros(2)})
