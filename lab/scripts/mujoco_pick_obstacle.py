#!/usr/bin/env python3
"""qmp's PickObstacle (SPEC section 2) in MuJoCo: Gymnasium-Robotics 1.4.2's
FetchPickAndPlace-v4 model with the wall across the table, the gripper
starting above (1.3, 0.95, 0.5), the block at the gripper's xy +
U(-0.06, 0.06)^2 and goals at (1.3 + U(-0.2, 0.2), 0.55 + U(-0.1, 0.1), 0.40)
beyond the wall, 120 steps. The controlled comparison of issue 30: G-HGG with
qmp's learner in MuJoCo's physics against the same in qmp's simulator.

Importing this module registers `FetchPickObstacle-v0`
(experiments/train_gym.py does so for plan rows that name it). Run it to
check the env: a scripted pick-over-the-wall succeeds in it, and its
resets follow the task's distributions:

    VENV/bin/python lab/scripts/mujoco_pick_obstacle.py --episodes 50
"""

import argparse
import os
import pathlib
import shutil
import tempfile

import gymnasium as gym
import numpy as np
from gymnasium_robotics.envs.fetch.fetch_env import MujocoFetchEnv
from gymnasium.utils.ezpickle import EzPickle

# qmp_sim::task: the wall, the gripper start, the goal region and height.
WALL_CENTRE = (1.3, 0.75, 0.475)
WALL_HALF = (0.25, 0.04, 0.075)
GRIPPER_START = np.array([1.3, 0.95, 0.5])
BLOCK_RANGE = 0.06
GOAL_CENTRE = (1.3, 0.55)
GOAL_RANGE = (0.2, 0.1)
GOAL_Z = 0.40
EPISODE_STEPS = 120
ENV_ID = "FetchPickObstacle-v0"


def _model_path() -> str:
    """pick_and_place.xml with the wall, written beside a copy of the fetch
    XMLs (their includes and mesh paths are relative)."""
    import gymnasium_robotics

    assets = pathlib.Path(gymnasium_robotics.__file__).parent / "envs" / "assets"
    root = pathlib.Path(tempfile.mkdtemp(prefix="qmp-pick-obstacle-"))
    shutil.copytree(assets / "fetch", root / "fetch")
    for d in ("stls", "textures"):
        os.symlink(assets / d, root / d)
    xml = (assets / "fetch" / "pick_and_place.xml").read_text()
    table = '<body pos="1.3 0.75 0.2" name="table0">'
    assert table in xml, "Gymnasium-Robotics' pick_and_place.xml has changed: its table0 body is not where it was"
    wall = (
        f'<body pos="{WALL_CENTRE[0]} {WALL_CENTRE[1]} {WALL_CENTRE[2]}" name="wall0">'
        f'<geom size="{WALL_HALF[0]} {WALL_HALF[1]} {WALL_HALF[2]}" type="box" mass="2000" material="table_mat"></geom>'
        "</body>\n\t\t"
    )
    path = root / "fetch" / "pick_obstacle.xml"
    path.write_text(xml.replace(table, wall + table))
    return str(path)


class MujocoFetchPickObstacleEnv(MujocoFetchEnv, EzPickle):
    """FetchPickAndPlace-v4's robot, table and block, with qmp's PickObstacle wall, starts and goals."""

    def __init__(self, reward_type="sparse", **kwargs):
        initial_qpos = {
            "robot0:slide0": 0.405,
            "robot0:slide1": 0.48,
            "robot0:slide2": 0.0,
            "object0:joint": [1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0],
        }
        MujocoFetchEnv.__init__(
            self,
            model_path=_model_path(),
            has_object=True,
            block_gripper=False,
            n_substeps=20,
            gripper_extra_height=0.2,
            target_in_the_air=False,
            target_offset=0.0,
            obj_range=BLOCK_RANGE,
            target_range=0.0,
            distance_threshold=0.05,
            initial_qpos=initial_qpos,
            reward_type=reward_type,
            **kwargs,
        )
        EzPickle.__init__(self, reward_type=reward_type, **kwargs)

    def _env_setup(self, initial_qpos):
        # The stock setup puts the gripper at (1.34, 0.75, 0.555), over the
        # wall's top: from there up, across and down to qmp's start.
        super()._env_setup(initial_qpos)
        here = self._utils.get_site_xpos(self.model, self.data, "robot0:grip").copy()
        for target in ([here[0], here[1], 0.7], [*GRIPPER_START[:2], 0.7], GRIPPER_START):
            # The mocap holds the gripper link, which sits off the grip point.
            site = self._utils.get_site_xpos(self.model, self.data, "robot0:grip")
            offset = self.data.mocap_pos[0] - site
            self._utils.set_mocap_pos(self.model, self.data, "robot0:mocap", np.array(target) + offset)
            for _ in range(20):
                self._mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
        self.initial_gripper_xpos = self._utils.get_site_xpos(self.model, self.data, "robot0:grip").copy()
        err = np.linalg.norm(self.initial_gripper_xpos - GRIPPER_START)
        assert err < 0.01, f"the gripper did not reach its start: {self.initial_gripper_xpos} ({err:.4f} m off)"
        self.height_offset = self._utils.get_site_xpos(self.model, self.data, "object0")[2]

    def _reset_sim(self):
        self._mujoco.mj_resetData(self.model, self.data)
        self.data.time = self.initial_time
        self.data.qpos[:] = np.copy(self.initial_qpos)
        self.data.qvel[:] = np.copy(self.initial_qvel)
        if self.model.na != 0:
            self.data.act[:] = None
        xy = self.initial_gripper_xpos[:2] + self.np_random.uniform(-BLOCK_RANGE, BLOCK_RANGE, size=2)
        q = self._utils.get_joint_qpos(self.model, self.data, "object0:joint").copy()
        q[:2] = xy
        q[3:] = (1.0, 0.0, 0.0, 0.0)
        self._utils.set_joint_qpos(self.model, self.data, "object0:joint", q)
        self._mujoco.mj_forward(self.model, self.data)
        return True

    def _sample_goal(self):
        dx, dy = (self.np_random.uniform(-r, r) for r in GOAL_RANGE)
        return np.array([GOAL_CENTRE[0] + dx, GOAL_CENTRE[1] + dy, GOAL_Z])


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=MujocoFetchPickObstacleEnv, max_episode_steps=EPISODE_STEPS)


def scripted(obs: dict, phase: list) -> np.ndarray:
    """A pick over the wall: above the block, down, close, up to 0.65, over
    the goal, down, open. `phase` carries the step of the script."""
    o, g = obs["observation"], obs["desired_goal"]
    grip, block = o[:3], o[3:6]
    a = np.zeros(4)

    def toward(p, grip_cmd):
        a[:3] = np.clip((np.asarray(p) - grip) * 10.0, -1.0, 1.0)
        a[3] = grip_cmd
        return np.linalg.norm(np.asarray(p) - grip) < 0.01

    if phase[0] == 0 and toward([block[0], block[1], block[2] + 0.05], 1.0):
        phase[0] = 1
    elif phase[0] == 1 and toward(block, 1.0):
        phase[0], phase[1] = 2, 0
    elif phase[0] == 2:
        toward(block, -1.0)
        phase[1] += 1
        if phase[1] > 5:
            phase[0] = 3
    elif phase[0] == 3 and toward([grip[0], grip[1], 0.65], -1.0):
        phase[0] = 4
    elif phase[0] == 4 and toward([g[0], g[1], 0.65], -1.0):
        phase[0] = 5
    elif phase[0] == 5:
        toward([g[0], g[1], g[2] + 0.03], -1.0)
    return a.astype(np.float32)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=10000)
    a = p.parse_args()
    env = gym.make(ENV_ID)
    wins, starts, goals, lifted = 0, [], [], 0
    for k in range(a.episodes):
        obs, _ = env.reset(seed=a.seed + k)
        starts.append(obs["observation"][3:6].copy())
        goals.append(obs["desired_goal"].copy())
        phase, info, top = [0, 0], {}, 0.0
        for _ in range(EPISODE_STEPS):
            obs, _, _, _, info = env.step(scripted(obs, phase))
            top = max(top, obs["observation"][5])
        wins += bool(info["is_success"])
        lifted += top > WALL_CENTRE[2] + WALL_HALF[2]
    s, g = np.array(starts), np.array(goals)
    print(f"{ENV_ID}: gripper start {env.unwrapped.initial_gripper_xpos.round(4)}")
    print(f"block starts x {s[:, 0].min():.3f}..{s[:, 0].max():.3f}, y {s[:, 1].min():.3f}..{s[:, 1].max():.3f}, z {s[:, 2].min():.4f}..{s[:, 2].max():.4f}")
    print(f"goals x {g[:, 0].min():.3f}..{g[:, 0].max():.3f}, y {g[:, 1].min():.3f}..{g[:, 1].max():.3f}, z {g[:, 2].min():.3f}")
    print(f"scripted pick over the wall: {wins}/{a.episodes} succeed, {lifted} carried the block above the wall's top")


if __name__ == "__main__":
    main()
