"""Things that act on a task's observations: the scripted experts and saved policies.

Both take the goal-env observation dict, of one environment (arrays of shape
``(obs_dim,)`` and ``(3,)``) or of a batch (leading dimension ``n``, as the
vector environment gives them), and return float32 actions of shape ``(4,)``
or ``(n, 4)``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from . import _native
from .env import check_task


def _rows(obs: Any, obs_dim: int) -> tuple[bytes, bytes, bool]:
    """The observation and desired goal of ``obs`` as float32 bytes, and whether it was one row."""
    if not isinstance(obs, dict) or "observation" not in obs or "desired_goal" not in obs:
        raise TypeError("obs must be a goal-env observation: a dict with 'observation' and 'desired_goal'")
    o = np.asarray(obs["observation"], dtype=np.float32)
    g = np.asarray(obs["desired_goal"], dtype=np.float32)
    if o.shape[-1:] != (obs_dim,) or o.ndim > 2:
        raise ValueError(f"obs['observation'] must have shape ({obs_dim},) or (n, {obs_dim}), got {o.shape}")
    if g.shape != o.shape[:-1] + (3,):
        raise ValueError(f"obs['desired_goal'] must have shape {o.shape[:-1] + (3,)}, got {g.shape}")
    return np.ascontiguousarray(o).tobytes(), np.ascontiguousarray(g).tobytes(), o.ndim == 1


def _actions(raw: bytearray, single: bool) -> np.ndarray:
    a = np.frombuffer(raw, dtype=np.float32).reshape(-1, 4)
    return a[0] if single else a


class _Acting:
    """What the experts and the primitives share: ``act`` on observation dicts of ``self.task``."""

    _native: Any
    _obs_dim: int

    def act(self, obs: dict) -> np.ndarray:
        """The action(s) for one observation dict of ``self.task`` or a batch of them."""
        o, g, single = _rows(obs, self._obs_dim)
        return _actions(self._native.act(o, g), single)

    __call__ = act


class Expert(_Acting):
    """A task's scripted expert: stateless, it reads the phase of its manoeuvre off the observation."""

    def __init__(self, task: str):
        self.task = check_task(task)
        self._obs_dim = _native.task_spec(task)[0]
        self._native = _native.Expert(task)

    def __repr__(self) -> str:
        return f"Expert({self.task!r})"


class Primitive(_Acting):
    """A saved policy's deterministic actor (a shipped primitive, or any exported policy directory)."""

    def __init__(self, native: Any, name: str):
        self._native = native
        self.name = name
        self.task = native.task
        self.trained_on = native.trained_on
        self._obs_dim = _native.task_spec(self.task)[0]

    def __repr__(self) -> str:
        return f"Primitive({self.name!r}, task={self.task!r}, trained_on={self.trained_on!r})"


def expert(task: str) -> Expert:
    """The scripted expert of ``task`` (``"reach"``, ``"push"``, ...)."""
    return Expert(task)


def shipped_primitives() -> list[str]:
    """Names of the primitives compiled into this package (the repository's ``primitives/``)."""
    return list(_native.shipped_names())


def primitive(name: str, task: str | None = None) -> Primitive:
    """A shipped primitive by name, reading the observations of ``task`` (default: its own task).

    A primitive reads some observation fields (the reach primitive: the
    gripper's); ``task`` may be any task that observes them all.
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a str, got {type(name).__name__}")
    if task is not None:
        check_task(task)
    return Primitive(_native.shipped_policy(name, task), name)


def load_primitive(path: str | os.PathLike, task: str | None = None) -> Primitive:
    """A policy directory (``policy.json`` + ``policy.safetensors``, as ``qmp export-primitive`` writes)."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    if task is not None:
        check_task(task)
    return Primitive(_native.load_policy(os.fspath(path), task), os.fspath(path))
