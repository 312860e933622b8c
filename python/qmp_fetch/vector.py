"""Many environments of one task stepped in Rust per call, behind Gymnasium's vector API.

``FetchVectorEnv`` is what ``gymnasium.make_vec("qmp/FetchPush-v0", num_envs=N,
vectorization_mode="vector_entry_point")`` builds. Sub-environment ``i`` behaves
exactly as a single :class:`~qmp_fetch.FetchEnv` would in Gymnasium's
``SyncVectorEnv``: ``reset(seed=s)`` gives it seed ``s + i``, and each autoreset
draws its next seed from its own generator, seeded as the single environment's.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _native
from .env import as_actions, check_seed, check_task, observation_space, sparse_reward, split_rows


def _positive(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


class FetchVectorEnv(VectorEnv):
    """``num_envs`` copies of one task in one native batch, autoreset on the next step.

    ``num_threads`` splits each step over that many threads (the GIL is
    released while they run); 1 steps them all on the calling thread.
    Episodes are truncated after ``max_episode_steps`` (default: the task's
    episode length); they never terminate, as in Gymnasium-Robotics.
    ``physics`` names the simulator's preset, as for ``FetchEnv``.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        task: str = "push",
        max_episode_steps: int | None = None,
        num_threads: int = 1,
        render_mode: str | None = None,
        physics: str = "default",
    ):
        self.task = check_task(task)
        num_envs, num_threads = _positive("num_envs", num_envs), _positive("num_threads", num_threads)
        if render_mode is not None:
            raise ValueError("render_mode: the vector environment does not render; render a single FetchEnv")
        obs_dim, _, action_dim, episode_len, threshold = _native.task_spec(task)
        self.num_envs = num_envs
        if max_episode_steps is None:
            max_episode_steps = episode_len
        self.max_episode_steps = _positive("max_episode_steps", max_episode_steps)
        self.distance_threshold = threshold
        self.render_mode = None
        self._obs_dim = obs_dim
        self._native = _native.VecEnv(task, num_envs, num_threads, physics=physics)
        self.single_observation_space = observation_space(task)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(action_dim,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._action_shape = (self.num_envs, action_dim)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._has_reset = False

    @property
    def num_threads(self) -> int:
        return self._native.threads

    def _next_seed(self, i: int) -> int:
        """The seed a single environment would draw for its next episode."""
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return int(self._rngs[i].integers(0, 2**63))

    def _seeds(self, seed: Any) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ValueError(f"seed: {len(seed)} seeds for {self.num_envs} environments")
            return [check_seed(s, "seed") for s in seed]
        seed = check_seed(seed)
        return [seed + i for i in range(self.num_envs)]

    def _obs(self, rows: bytearray) -> dict[str, np.ndarray]:
        return split_rows(np.frombuffer(rows, dtype=np.float32).reshape(self.num_envs, -1), self._obs_dim)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Resets every sub-environment, or those of ``options["reset_mask"]``."""
        mask = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},)")
            if not self._has_reset and not mask.all():
                raise ValueError("options['reset_mask']: the first reset must reset every environment")
        seeds = self._seeds(seed)
        indices = [int(i) for i in np.flatnonzero(mask)]
        episode_seeds = []
        for i in indices:
            if seeds[i] is not None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
                episode_seeds.append(seeds[i])
            else:
                episode_seeds.append(self._next_seed(i))
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        rows = self._native.reset(indices, episode_seeds)
        self._elapsed[mask] = 0
        self._autoreset[mask] = False
        self._has_reset = True
        return self._obs(rows), {}

    def step(self, actions):
        """Steps every sub-environment; those that ended on the last step start their next episode instead."""
        if not self._has_reset:
            raise gym.error.ResetNeeded("call reset() before step()")
        resets = [int(i) for i in np.flatnonzero(self._autoreset)]
        seeds = [self._next_seed(i) for i in resets]
        rows, rewards, success = self._native.step(as_actions(actions, self._action_shape, "actions"), resets, seeds)
        self._elapsed += 1
        self._elapsed[self._autoreset] = 0
        truncated = self._elapsed >= self.max_episode_steps
        terminated = np.zeros(self.num_envs, dtype=bool)
        # As Gymnasium's vector envs: a sub-environment that started a new
        # episode reports its reset's info (none), the others their step's.
        stepped = ~self._autoreset
        info = {}
        if stepped.any():
            info = {"is_success": np.frombuffer(success, dtype=np.uint8).astype(np.float32), "_is_success": stepped}
        self._autoreset = truncated.copy()
        return self._obs(rows), np.frombuffer(rewards, dtype=np.float32), terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info):
        """Sparse reward ``-(distance > threshold)``, float32, over any leading batch shape."""
        return sparse_reward(achieved_goal, desired_goal, self.distance_threshold)

    def close_extras(self, **kwargs: Any) -> None:
        self._native = None
