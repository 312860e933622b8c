"""qmp's trainer from Python (``qmp_fetch.train``) on any Gymnasium goal env.

- On qmp's own ``qmp/FetchReach-v0`` it is ``qmp train``: the same seed and
  settings give the same progress table, digit for digit but the seconds
  (the environment seam changes nothing of a run).
- A resumed run goes on as if never stopped.
- HER learns MuJoCo's ``FetchReach-v4`` (Gymnasium-Robotics; skipped
  without it) to 90% within a few cycles, and a goal env written here, in
  pure Python, of its own shape, learns too.
- Bad input gets a clear error before any run directory is made: an env
  that is not a goal env, an action space other than Box(-1, 1), a reward
  other than the sparse one; and, once running, observations that change
  width or hold NaN.
"""

import csv
import json
import os
import pathlib
import subprocess

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import qmp_fetch
from test_policies import REPO, qmp_cli

#: A short protocol (the paper's networks and update), so that CI can afford it.
SHORT = ["warmup_steps=500", "episodes_per_cycle=5", "batches_per_episode=10", "test_episodes=10", "threads=1"]


def table(run):
    """progress.csv without its seconds column."""
    with open(pathlib.Path(run) / "progress.csv") as f:
        rows = list(csv.reader(f))
    drop = rows[0].index("seconds")
    return [[v for i, v in enumerate(r) if i != drop] for r in rows]


def test_qmp_reach_from_python_is_qmp_train(tmp_path):
    py = qmp_fetch.train(
        "qmp/FetchReach-v0", method="her", seed=4, cycles=2, set=SHORT, out=tmp_path / "py", primitives_dir=REPO / "primitives"
    )
    assert py["cycles"] == 2 and py["task"] == "qmp/FetchReach-v0"
    cli = [qmp_cli(), "train", "reach", "--method", "her", "--seed", "4", "--cycles", "2", "--out", str(tmp_path / "cli")]
    for s in SHORT:
        cli += ["--set", s]
    subprocess.run(cli, check=True, cwd=REPO, capture_output=True)
    assert table(tmp_path / "py") == table(tmp_path / "cli")
    record = json.loads((tmp_path / "py" / "run.json").read_text())
    assert record["task"] == "qmp/FetchReach-v0"
    assert record["env"]["like"] == "reach"
    assert dict(record["env"]["packages"])["gymnasium"] == gym.__version__
    for name in ("success.png", "config.toml", "checkpoint.bin", "commands.txt"):
        assert (tmp_path / "py" / name).exists(), name


def test_a_resumed_run_goes_on_as_if_never_stopped(tmp_path):
    args = dict(method="her", seed=5, set=SHORT, primitives_dir=REPO / "primitives")
    qmp_fetch.train("qmp/FetchReach-v0", cycles=2, out=tmp_path / "straight", **args)
    qmp_fetch.train("qmp/FetchReach-v0", cycles=1, out=tmp_path / "stopped", **args)
    r = qmp_fetch.train("qmp/FetchReach-v0", cycles=2, resume=tmp_path / "stopped")
    assert r["cycles"] == 2
    assert table(tmp_path / "stopped") == table(tmp_path / "straight")
    with pytest.raises(RuntimeError, match="trained in `qmp/FetchReach-v0`"):
        qmp_fetch.train("qmp/FetchPush-v0", cycles=3, resume=tmp_path / "stopped")


def test_her_learns_mujoco_reach(tmp_path):
    gymnasium_robotics = pytest.importorskip("gymnasium_robotics")
    gym.register_envs(gymnasium_robotics)
    # The paper's protocol (50 episodes a cycle, 100 test episodes).
    r = qmp_fetch.train("FetchReach-v4", method="her", seed=0, cycles=3, stop_at=0.9, set=["threads=1"], out=tmp_path / "mj")
    assert r["success_rate"] >= 0.9, r
    record = json.loads((tmp_path / "mj" / "run.json").read_text())
    assert record["env"]["id"] == "FetchReach-v4" and record["env"]["like"] == "reach"
    assert "mujoco" in dict(record["env"]["packages"])


class Plane(gym.Env):
    """A goal env of its own: a point on a plane pushed by its 2-d action
    toward a goal; 2-d goals, 15 steps, success within 0.1."""

    distance_threshold = 0.1
    dim = 2

    def __init__(self, nan_at=None, widen_at=None):
        box = lambda n: spaces.Box(-np.inf, np.inf, (n,), np.float32)  # noqa: E731
        n = self.dim
        self.observation_space = spaces.Dict({"observation": box(2 * n), "achieved_goal": box(n), "desired_goal": box(n)})
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.nan_at, self.widen_at, self.resets = nan_at, widen_at, 0

    def _obs(self):
        o = np.concatenate([self.pos, self.goal - self.pos]).astype(np.float32)
        if self.widen_at is not None and self.resets >= self.widen_at:
            o = np.concatenate([o, [0.0]]).astype(np.float32)
        if self.nan_at is not None and self.resets >= self.nan_at:
            o[0] = np.nan
        return {"observation": o, "achieved_goal": self.pos.astype(np.float32), "desired_goal": self.goal.astype(np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.resets += 1
        self.pos = self.np_random.uniform(-0.5, 0.5, self.dim)
        self.goal = self.np_random.uniform(-0.5, 0.5, self.dim)
        return self._obs(), {}

    def step(self, action):
        self.pos = np.clip(self.pos + 0.1 * np.asarray(action), -1, 1)
        success = float(np.linalg.norm(self.pos - self.goal) <= self.distance_threshold)
        return self._obs(), success - 1.0, False, False, {"is_success": success}

    def compute_reward(self, achieved_goal, desired_goal, info):
        d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return -(d > self.distance_threshold).astype(np.float32)


def test_a_goal_env_of_its_own_learns(tmp_path):
    r = qmp_fetch.train(
        Plane,
        seed=1,
        cycles=20,
        stop_at=0.8,
        episode_len=15,
        set=["warmup_steps=300", "episodes_per_cycle=10", "batches_per_episode=20", "test_episodes=20", "hidden=[64, 64]"],
        out=tmp_path / "plane",
    )
    rows = table(tmp_path / "plane")
    first = float(rows[1][rows[0].index("success_rate")])
    # From chance to 80%: learnt, not found.
    assert first < 0.3 and r["success_rate"] >= 0.8, (first, r)
    config = (tmp_path / "plane" / "config.toml").read_text()
    assert 'prioritization = "uniform"' in config
    record = json.loads((tmp_path / "plane" / "run.json").read_text())
    assert record["env"]["like"] is None and record["env"]["shape"]["goal_dim"] == 2


class Space(Plane):
    """Plane in 3-d (goals that are points, as HGG plans); it counts the
    goals HGG set."""

    dim = 3
    goals_set = 0

    @property
    def goal(self):
        return self._goal

    @goal.setter
    def goal(self, g):
        if getattr(self, "_goal", None) is not None:
            Space.goals_set += 1
        self._goal = np.asarray(g, dtype=np.float64)

    def reset(self, *, seed=None, options=None):
        self._goal = None
        return super().reset(seed=seed, options=options)


def test_hgg_plans_from_the_envs_own_resets(tmp_path):
    Space.goals_set = 0
    args = dict(
        method="hgg",
        seed=2,
        episode_len=15,
        set=["warmup_steps=150", "episodes_per_cycle=10", "batches_per_episode=5", "test_episodes=10", "hidden=[32, 32]"],
    )
    qmp_fetch.train(Space, cycles=3, out=tmp_path / "hgg", **args)
    rows = table(tmp_path / "hgg")
    distance = [float(r[rows[0].index("goal_distance")]) for r in rows[1:]]
    # Each cycle planned from the replay: its goals lie some way from the targets.
    assert len(distance) == 3 and all(d > 0.0 for d in distance), distance
    # Every training episode explored toward a generated goal, set on the env.
    assert Space.goals_set == 30, Space.goals_set
    # Resumed, it plans on as before.
    r = qmp_fetch.train(Space, episode_len=15, cycles=4, resume=tmp_path / "hgg")
    assert r["cycles"] == 4 and Space.goals_set == 40


def test_hgg_needs_point_goals_and_g_hgg_a_qmp_tasks_geometry(tmp_path):
    with pytest.raises(RuntimeError, match="goals that are points"):
        qmp_fetch.train(Plane, method="hgg", episode_len=15, out=tmp_path / "x")
    no_run(tmp_path / "x")
    with pytest.raises(RuntimeError, match="walls of one of qmp's tasks"):
        qmp_fetch.train(Space, method="g-hgg", episode_len=15, out=tmp_path / "x")
    no_run(tmp_path / "x")


def no_run(out):
    assert not pathlib.Path(out).exists(), "a refused start leaves no run directory"


def test_an_env_that_is_not_a_goal_env_is_refused(tmp_path):
    with pytest.raises(TypeError, match="is not a goal env"):
        qmp_fetch.train("CartPole-v1", out=tmp_path / "x")
    no_run(tmp_path / "x")


def test_an_action_space_other_than_minus_one_to_one_is_refused(tmp_path):
    class Wide(Plane):
        def __init__(self):
            super().__init__()
            self.action_space = spaces.Box(-2.0, 2.0, (2,), np.float32)

    with pytest.raises(TypeError, match=r"Box\(-1, 1, \(2,\)\)"):
        qmp_fetch.train(Wide, episode_len=15, out=tmp_path / "x")
    no_run(tmp_path / "x")


def test_a_reward_other_than_the_sparse_one_is_refused(tmp_path):
    class Dense(Plane):
        def compute_reward(self, achieved_goal, desired_goal, info):
            return -np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)

    with pytest.raises(ValueError, match="sparse reward"):
        qmp_fetch.train(Dense, episode_len=15, out=tmp_path / "x")
    no_run(tmp_path / "x")
    with pytest.raises(ValueError, match="pass episode_len="):
        qmp_fetch.train(Plane, out=tmp_path / "x")
    no_run(tmp_path / "x")


@pytest.mark.parametrize(
    "make, error, match",
    [
        (lambda: Plane(nan_at=3), RuntimeError, "observation of environment 0 is not finite"),
        (lambda: Plane(widen_at=3), ValueError, "observation has 5 values, the run was started with 4"),
    ],
)
def test_observations_that_change_width_or_hold_nan_stop_the_run(tmp_path, make, error, match):
    with pytest.raises(error, match=match):
        qmp_fetch.train(make, episode_len=15, set=["warmup_steps=15"], cycles=1, out=tmp_path / "x")


def test_qmp_needs_the_fields_its_primitives_read(tmp_path):
    with pytest.raises(RuntimeError, match="needs primitives"):
        qmp_fetch.train(Plane, method="qmp", episode_len=15, out=tmp_path / "x", primitives=["reach"])
    no_run(tmp_path / "x")


def test_ctrl_c_leaves_a_run_that_resumes(tmp_path):
    import signal
    import sys
    import time

    out = tmp_path / "interrupted"
    # A shell's background job (`pytest ... &`, `nohup`) starts with SIGINT
    # ignored, and Python then installs no KeyboardInterrupt handler: the
    # child takes the one an interactive Python has, whoever launched pytest.
    code = (
        "import signal\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "import qmp_fetch\n"
        f"qmp_fetch.train('qmp/FetchReach-v0', method='her', seed=6, cycles=1000, set={SHORT!r}, out={str(out)!r})\n"
    )
    # `python -c` puts its working directory on sys.path: run it away from
    # python/ so that the installed package, not the source tree, is imported.
    p = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True, cwd=tmp_path)

    def cycles_done():
        return len(table(out)) - 1 if (out / "progress.csv").exists() else 0

    deadline = time.time() + 120
    while time.time() < deadline and cycles_done() < 2:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode != 0 and "KeyboardInterrupt" in err, err[-2000:]
    done = cycles_done()
    assert 2 <= done < 1000
    r = qmp_fetch.train("qmp/FetchReach-v0", cycles=done + 1, resume=out)
    assert r["cycles"] == done + 1
