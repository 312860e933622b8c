"""One Fetch task as a Gymnasium goal environment, as Gymnasium-Robotics' are.

The physics, rewards and the renderer are the Rust simulator's (``_native``);
this module gives them Gymnasium's shape: spaces, seeding, the info dict and
the goal-env methods that Hindsight Experience Replay calls.
"""

from __future__ import annotations

import numbers
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import error, spaces

from . import _native

#: Largest seed a task takes (seeds are unsigned 64-bit integers).
MAX_SEED = 2**64 - 1


def check_seed(seed: Any, name: str = "seed") -> int | None:
    """``seed`` as a Python int in [0, 2**64), or None; errors name the argument."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(f"{name} must be an int or None, got {type(seed).__name__}: {seed!r}")
    seed = int(seed)
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"{name} must be in [0, 2**64), got {seed}")
    return seed


def check_task(task: Any) -> str:
    """``task`` if it names one of the five tasks; else an error that lists them."""
    names = _native.task_names()
    if not isinstance(task, str):
        raise TypeError(f"task must be a str, one of {', '.join(names)}; got {type(task).__name__}")
    if task not in names:
        raise ValueError(f"task: unknown task {task!r}; expected one of {', '.join(names)}")
    return task


def as_actions(action: Any, shape: tuple[int, ...], name: str = "action") -> bytes:
    """``action`` as float32 bytes, checked to have ``shape``; NaN is refused by the simulator."""
    try:
        a = np.asarray(action, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name} must be an array of numbers of shape {shape}, got {type(action).__name__}") from e
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {a.shape}")
    return a.tobytes()


def goal_distance(goal_a: Any, goal_b: Any) -> np.ndarray:
    """Euclidean distance over the last axis, in float32 as the simulator computes it."""
    a = np.asarray(goal_a, dtype=np.float32)
    b = np.asarray(goal_b, dtype=np.float32)
    if a.shape != b.shape or a.shape[-1:] != (3,):
        raise ValueError(f"achieved_goal and desired_goal must share a shape (..., 3), got {a.shape} and {b.shape}")
    d = a - b
    # The simulator's order of operations, so rewards agree to the bit.
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])


def sparse_reward(achieved_goal: Any, desired_goal: Any, threshold: float) -> np.ndarray:
    """The tasks' reward ``-(distance > threshold)``, float32, over any leading batch shape."""
    return -(goal_distance(achieved_goal, desired_goal) > threshold).astype(np.float32)


def observation_space(task: str) -> spaces.Dict:
    """The Dict space of ``task``'s observations (float32, as the simulator gives them)."""
    obs_dim, goal_dim, _, _, _ = _native.task_spec(task)

    def box(n: int) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)

    return spaces.Dict(
        {"observation": box(obs_dim), "achieved_goal": box(goal_dim), "desired_goal": box(goal_dim)}
    )


def split_rows(rows: np.ndarray, obs_dim: int) -> dict[str, np.ndarray]:
    """Rows of observation ++ achieved goal ++ desired goal, as the goal-env dict."""
    return {
        "observation": rows[..., :obs_dim],
        "achieved_goal": rows[..., obs_dim : obs_dim + 3],
        "desired_goal": rows[..., obs_dim + 3 :],
    }


class GoalEnv(gym.Env):
    """A goal-based environment, with Gymnasium-Robotics' ``GoalEnv`` contract.

    The observation space is a ``Dict`` with ``observation``, ``achieved_goal``
    and ``desired_goal``; :meth:`compute_reward` is a pure, vectorised function
    of the goals, so that ``step``'s reward equals
    ``compute_reward(obs["achieved_goal"], obs["desired_goal"], info)``.
    """

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if not isinstance(self.observation_space, spaces.Dict):
            raise error.Error("GoalEnv requires an observation space of type gymnasium.spaces.Dict")
        for key in ("observation", "achieved_goal", "desired_goal"):
            if key not in self.observation_space.spaces:
                raise error.Error(f'GoalEnv requires the "{key}" key to be part of the observation dictionary.')

    def compute_reward(self, achieved_goal, desired_goal, info):
        raise NotImplementedError

    def compute_terminated(self, achieved_goal, desired_goal, info):
        raise NotImplementedError

    def compute_truncated(self, achieved_goal, desired_goal, info):
        raise NotImplementedError


class FetchEnv(GoalEnv):
    """One of the five Fetch tasks, simulated in Rust (rapier3d).

    ``reset(seed=s)`` starts the simulator's episode ``s`` (the same episode
    as the Rust CLI's seed ``s``); ``reset()`` without a seed draws the next
    episode's seed from the environment's generator. Episodes end through the
    ``TimeLimit`` wrapper that ``gymnasium.make`` adds (the task's episode
    length), as in Gymnasium-Robotics: the environment itself never
    terminates or truncates. ``physics`` names the simulator's contact and
    finger model: ``"default"`` (the same as ``"calibrated-floor"``, fitted to
    MuJoCo's exploration, with a floor under the table: docs/sim.md),
    ``"calibrated-lag"`` (the same without the floor), ``"calibrated"``
    (without the gripper's lag either), or ``"original"``, what every run used until
    2026-12-24; ``gym.make("qmp/FetchPickAndPlace-v0",
    physics="original")`` passes it on.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, task: str = "push", render_mode: str | None = None, physics: str = "default"):
        self.task = check_task(task)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._obs_dim, _, self._action_dim, self.episode_len, self.distance_threshold = _native.task_spec(task)
        self._native = _native.Env(task, record=render_mode == "rgb_array", physics=physics)
        self._action_shape = (self._action_dim,)
        self.observation_space = observation_space(task)
        self.action_space = spaces.Box(-1.0, 1.0, shape=self._action_shape, dtype=np.float32)
        self._closed = False

    def _obs(self, row: bytearray) -> dict[str, np.ndarray]:
        return split_rows(np.frombuffer(row, dtype=np.float32), self._obs_dim)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        seed = check_seed(seed)
        super().reset(seed=seed)
        episode = seed if seed is not None else int(self.np_random.integers(0, 2**63))
        return self._obs(self._native.reset(episode)), {}

    def step(self, action):
        row, reward, success, _ = self._native.step(as_actions(action, self._action_shape))
        obs = self._obs(row)
        info = {"is_success": float(success)}
        terminated = self.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info)
        truncated = self.compute_truncated(obs["achieved_goal"], obs["desired_goal"], info)
        return obs, float(reward), terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info):
        """Sparse reward ``-(distance > threshold)``, float32, over any leading batch shape."""
        return sparse_reward(achieved_goal, desired_goal, self.distance_threshold)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        """False: the tasks are continuing, as Gymnasium-Robotics' Fetch tasks."""
        return False

    def compute_truncated(self, achieved_goal, desired_goal, info):
        """False: truncation is the ``TimeLimit`` wrapper's (``max_episode_steps``)."""
        return False

    def render(self):
        """The current frame, a (260, 640, 3) uint8 array: a top and a side view with the episode's trails."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render mode: make the environment with render_mode='rgb_array'")
            return None
        shape = _native.frame_shape()
        return np.frombuffer(self._native.render(), dtype=np.uint8).reshape(*shape, 3)

    def close(self):
        self._closed = True
