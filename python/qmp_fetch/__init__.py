"""qmp's Fetch manipulation tasks (rapier3d, in Rust) as Gymnasium goal environments.

Importing the package registers five environments with Gymnasium::

    import gymnasium as gym
    import qmp_fetch

    env = gym.make("qmp/FetchPush-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    envs = gym.make_vec("qmp/FetchPush-v0", num_envs=64, vectorization_mode="vector_entry_point")

The scripted experts and the shipped primitives act on the same observations:
``qmp_fetch.expert("push").act(obs)``, ``qmp_fetch.primitive("reach", task="push").act(obs)``.

qmp's trainer runs on any Gymnasium goal env, MuJoCo's Fetch included::

    import gymnasium_robotics  # registers FetchPush-v4
    qmp_fetch.train("FetchPush-v4", method="qmp", primitives=["reach"], cycles=40, seed=0)
"""

from __future__ import annotations

import gymnasium as gym

from . import _native
from .env import FetchEnv, GoalEnv
from .policies import Expert, Primitive, expert, load_primitive, primitive, shipped_primitives
from .train import GoalEnvBatch, train
from .vector import FetchVectorEnv

__all__ = [
    "ENV_IDS",
    "Expert",
    "FetchEnv",
    "FetchVectorEnv",
    "GoalEnv",
    "GoalEnvBatch",
    "Primitive",
    "expert",
    "load_primitive",
    "primitive",
    "register_envs",
    "shipped_primitives",
    "train",
]

#: Gymnasium ids of the five tasks, by the CLI's task name.
ENV_IDS = {
    "reach": "qmp/FetchReach-v0",
    "push": "qmp/FetchPush-v0",
    "pick-and-place": "qmp/FetchPickAndPlace-v0",
    "pick-obstacle": "qmp/FetchPickObstacle-v0",
    "pick-and-throw": "qmp/FetchPickAndThrow-v0",
}


def register_envs() -> None:
    """Registers the five tasks with Gymnasium (done on import; calling again is harmless)."""
    for task, env_id in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="qmp_fetch.env:FetchEnv",
            vector_entry_point="qmp_fetch.vector:FetchVectorEnv",
            max_episode_steps=_native.task_spec(task)[3],
            kwargs={"task": task},
        )


register_envs()
