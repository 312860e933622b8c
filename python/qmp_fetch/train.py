"""Training with qmp's learner on any Gymnasium goal environment.

``train`` runs the same protocol, hyperparameters and TOML configs as
``qmp train`` (warm-up, then cycles of episodes, each stored and followed by
the learner's updates, then test episodes), with the Rust learner doing the
updates and the GIL released while it works. The environment is stepped
here, in Python: MuJoCo's Fetch from Gymnasium-Robotics, qmp's own
``qmp/Fetch*-v0``, or an environment of your own. It writes the run
directory ``qmp train`` writes (``progress.csv``, ``success.png``,
``config.toml``, ``run.json`` naming the environment and the package
versions, checkpoints), so ``qmp plot`` reads it and ``resume=`` continues
it; ``qmp eval`` runs its policy in qmp's simulator where the env is one of
qmp's tasks (``FetchPush-v4`` is push). Ctrl-C stops at once and leaves the
run at its last finished cycle, ready to resume.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _native
from .env import check_seed

__all__ = ["train", "GoalEnvBatch"]

#: Gymnasium-Robotics' Fetch ids and the qmp task each is (same observation
#: layout, goals and threshold).
_FETCH_LIKE = {
    "FetchReach": "reach",
    "FetchPush": "push",
    "FetchPickAndPlace": "pick-and-place",
    # Not in Gymnasium-Robotics: qmp's G-HGG tasks built on its Fetch model
    # (lab/scripts/mujoco_pick_obstacle.py).
    "FetchPickObstacle": "pick-obstacle",
}
_PACKAGES = ("gymnasium", "gymnasium-robotics", "mujoco", "numpy", "qmp-fetch")
_METHODS = ("her", "qmp", "curriculum", "hgg", "g-hgg")


def _like(env_id: str) -> str | None:
    """The qmp task an env id is (``FetchPush-v4``: push), or None."""
    m = re.fullmatch(r"(?:qmp/)?(Fetch[A-Za-z]+)-v\d+", env_id)
    if m is None:
        return None
    from . import ENV_IDS

    for task, qid in ENV_IDS.items():
        if qid == env_id:
            return task
    return None if env_id.startswith("qmp/") else _FETCH_LIKE.get(m.group(1))


def _packages() -> list[tuple[str, str]]:
    out = []
    for name in _PACKAGES:
        try:
            out.append((name, importlib.metadata.version(name)))
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def _box_width(space: Any, what: str) -> int:
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise TypeError(f"{what} must be a 1-d gymnasium.spaces.Box, got {space}")
    return int(space.shape[0])


def _shape(env: gym.Env, env_id: str, episode_len: int | None, threshold: float | None) -> tuple:
    """(obs_dim, goal_dim, action_dim, episode_len, threshold) of a goal env, checked."""
    space = env.observation_space
    keys = ("observation", "achieved_goal", "desired_goal")
    if not isinstance(space, spaces.Dict) or any(k not in space.spaces for k in keys):
        raise TypeError(
            f"{env_id} is not a goal env: its observation space must be a Dict with "
            f"'observation', 'achieved_goal' and 'desired_goal', got {space}"
        )
    obs_dim = _box_width(space["observation"], f"{env_id}: observation")
    goal_dim = _box_width(space["achieved_goal"], f"{env_id}: achieved_goal")
    if _box_width(space["desired_goal"], f"{env_id}: desired_goal") != goal_dim:
        raise TypeError(f"{env_id}: achieved_goal and desired_goal differ in width")
    a = env.action_space
    action_dim = _box_width(a, f"{env_id}: the action space")
    if not (np.all(a.low == -1.0) and np.all(a.high == 1.0)):
        raise TypeError(f"{env_id}: the action space must be Box(-1, 1, ({action_dim},)), got {a}")
    if not callable(getattr(env.unwrapped, "compute_reward", None)):
        raise TypeError(f"{env_id} is not a goal env: it has no compute_reward(achieved_goal, desired_goal, info)")
    if episode_len is None:
        episode_len = getattr(env.spec, "max_episode_steps", None) if env.spec is not None else None
    if episode_len is None:
        raise ValueError(f"{env_id} has no episode length (no max_episode_steps): pass episode_len=")
    if threshold is None:
        threshold = getattr(env.unwrapped, "distance_threshold", None)
    if threshold is None:
        raise ValueError(f"{env_id} names no success distance (no distance_threshold): pass threshold=")
    return obs_dim, goal_dim, action_dim, int(episode_len), float(threshold)


def _check_reward(env: gym.Env, env_id: str, goal_dim: int, threshold: float) -> None:
    """Refuses an env whose reward is not the sparse ``-(distance > threshold)``
    that the learner recomputes on relabelled goals."""
    rng = np.random.default_rng(0)
    scale = 3.0 * threshold / np.sqrt(goal_dim)
    a = rng.normal(0.0, scale, size=(64, goal_dim))
    b = a + rng.normal(0.0, scale, size=(64, goal_dim))
    want = -(np.linalg.norm(a - b, axis=-1) > threshold).astype(np.float32)
    got = np.asarray([env.unwrapped.compute_reward(a[i], b[i], {}) for i in range(64)], dtype=np.float32)
    bad = np.flatnonzero(np.abs(got - want) > 1e-6)
    if bad.size:
        i = bad[0]
        raise ValueError(
            f"{env_id}: compute_reward gives {got[i]} where the sparse reward -(distance > {threshold}) gives "
            f"{want[i]} (distance {np.linalg.norm(a[i] - b[i]):.4f}): qmp's learner relabels goals with that "
            "reward; pass threshold= if the env's success distance is another"
        )


class GoalEnvBatch:
    """A batch of goal envs, reset and stepped together for qmp's learner.

    ``reset(seeds)`` and ``step(actions)`` return the batch's observations,
    achieved and desired goals as float32 bytes (row-major) and whether each
    env succeeded (``info["is_success"]``). Every row is checked against the
    widths the run was started with, so an env whose observation changes
    width fails with its name and the field.
    """

    def __init__(self, envs: Sequence[gym.Env], env_id: str, obs_dim: int, goal_dim: int, action_dim: int):
        self.envs = list(envs)
        self.env_id = env_id
        self.widths = {"observation": obs_dim, "achieved_goal": goal_dim, "desired_goal": goal_dim}
        self.action_dim = action_dim

    def _rows(self, obs_list: list) -> tuple[bytes, bytes, bytes]:
        out = []
        for key, width in self.widths.items():
            rows = []
            for i, obs in enumerate(obs_list):
                row = np.asarray(obs[key], dtype=np.float32).reshape(-1)
                if row.shape[0] != width:
                    raise ValueError(
                        f"{self.env_id} (env {i}): {key} has {row.shape[0]} values, the run was started with {width}"
                    )
                rows.append(row)
            out.append(np.concatenate(rows).tobytes())
        return out[0], out[1], out[2]

    def reset(self, seeds: Sequence[int]):
        """Resets env ``i`` with ``seeds[i]``."""
        obs = [env.reset(seed=int(s))[0] for env, s in zip(self.envs, seeds)]
        return (*self._rows(obs), [False] * len(self.envs))

    def set_goal(self, i: int, goal: Sequence[float]) -> None:
        """Replaces env ``i``'s goal until its next reset (HGG's exploration
        goals): its ``unwrapped.goal``, which Gymnasium-Robotics' envs report
        as ``desired_goal`` and reward against."""
        env = self.envs[i].unwrapped
        if not hasattr(env, "goal"):
            raise TypeError(f"{self.env_id}: HGG sets exploration goals through env.unwrapped.goal, which this env lacks")
        env.goal = np.asarray(goal, dtype=np.asarray(env.goal).dtype).reshape(np.shape(env.goal))

    def step(self, actions: bytes):
        """Steps every env with its row of ``actions`` (float32 bytes)."""
        a = np.frombuffer(actions, dtype=np.float32).reshape(len(self.envs), self.action_dim)
        obs, success = [], []
        for env, row in zip(self.envs, a):
            o, _, _, _, info = env.step(row.copy())
            obs.append(o)
            success.append(bool(info.get("is_success", False)))
        return (*self._rows(obs), success)


def train(
    env: str | Callable[[], gym.Env],
    method: str | None = None,
    cycles: int | None = None,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    resume: str | os.PathLike | None = None,
    primitives: Sequence[str] = (),
    config: str | os.PathLike | None = None,
    set: dict[str, Any] | Sequence[str] | None = None,
    stop_at: float | None = None,
    test_envs: int = 10,
    primitives_dir: str | os.PathLike | None = None,
    episode_len: int | None = None,
    threshold: float | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Trains (or with ``resume=DIR`` continues) a run of qmp's learner in ``env``.

    ``env`` is a registered Gymnasium id (``"FetchPush-v4"`` once
    ``gymnasium_robotics`` is imported, ``"qmp/FetchPush-v0"``) or a factory
    of goal envs. ``method`` is ``her``, ``qmp`` (QMP-HER: needs primitives,
    which read qmp's Fetch observation fields) or ``curriculum``; by default
    ``qmp`` where the configuration lists primitives, else ``her``. The
    configuration is ``qmp train``'s: the shipped ``configs/<task>.toml`` of
    the qmp task the env is (``FetchPush-v4``: push), or the defaults, then
    ``config=`` (a TOML file) and ``set=`` (``{"batch_size": 128}`` or
    ``["batch_size=128"]``). ``cycles`` defaults to 50 for a new run and to
    the run's own on resume; ``stop_at=0.9`` stops at the first cycle with
    90% test success. Test episodes run ``test_envs`` at a time. Returns the
    summary ``qmp train`` prints (task, method, cycles, success_rate, run).
    """
    if method is not None and method not in _METHODS:
        raise ValueError(f"method: unknown method {method!r}; expected one of {', '.join(_METHODS)}")
    if cycles is not None and (isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 0):
        raise ValueError(f"cycles must be a non-negative int, got {cycles!r}")
    seed = check_seed(seed)
    if stop_at is not None and not 0.0 < float(stop_at) <= 1.0:
        raise ValueError(f"stop_at must be a success rate in (0, 1], got {stop_at!r}")
    if not isinstance(test_envs, int) or test_envs < 1:
        raise ValueError(f"test_envs must be a positive int, got {test_envs!r}")
    if isinstance(env, str):
        env_id = env
        kwargs = dict(env_kwargs or {})

        def make() -> gym.Env:
            return gym.make(env_id, **kwargs)

    elif callable(env):
        make = env
        env_id = getattr(env, "__name__", type(env).__name__)
    else:
        raise TypeError(f"env must be a Gymnasium id or a factory of envs, got {type(env).__name__}")
    probe = make()
    try:
        shape = _shape(probe, env_id, episode_len, threshold)
        _check_reward(probe, env_id, shape[1], shape[4])
    finally:
        probe.close()
    like = _like(env_id) if isinstance(env, str) else None
    if like is not None and tuple(_native.task_spec(like)[:4]) != shape[:4]:
        like = None
    obs_dim, goal_dim, action_dim, _, _ = shape
    batch = lambda n: GoalEnvBatch([make() for _ in range(n)], env_id, obs_dim, goal_dim, action_dim)  # noqa: E731
    if isinstance(set, dict):
        overrides = [f"{k}={_toml(v)}" for k, v in set.items()]
    else:
        overrides = [str(s) for s in (set or ())]
    if primitives_dir is None:
        primitives_dir = os.environ.get("QMP_PRIMITIVES", "primitives")
    # As the qmp CLI: the learner splits its own work over `threads`, so
    # candle's matrix products stay on one thread each (else they spread over
    # the same cores again, and look the thread count up at every product).
    os.environ.setdefault("RAYON_NUM_THREADS", "1")
    line = _native.train(
        (env_id, like, _packages(), *shape),
        batch(1),
        1,
        batch(test_envs),
        test_envs,
        batch(1),
        method or "",
        cycles,
        seed,
        None if out is None else os.fspath(out),
        None if resume is None else os.fspath(resume),
        None if config is None else os.fspath(config),
        overrides,
        [str(p) for p in primitives],
        os.fspath(primitives_dir),
        None if stop_at is None else float(stop_at),
    )
    import json

    return json.loads(line)


def _toml(v: Any) -> str:
    """A Python value as a TOML value for ``set=``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    raise TypeError(f"set: cannot write {v!r} as a TOML value")
