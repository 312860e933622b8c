"""Stable-Baselines3's HER trains qmp/FetchReach-v0, as SB3 users train Gymnasium-Robotics' FetchReach.

SAC with ``HerReplayBuffer`` (future strategy, 4 sampled goals) and SB3's
``VecNormalize`` for the observations, with RL Baselines3 Zoo's FetchReach
hyperparameters (gamma 0.95, learning rate 1e-3, batch 256, one 64x64
critic); no SB3 code is changed. About a minute on 2 cores.
"""

import time

import gymnasium as gym
import pytest

import qmp_fetch

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")
from stable_baselines3 import SAC, HerReplayBuffer  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

ENV_ID = qmp_fetch.ENV_IDS["reach"]
TRAIN_STEPS = 4000
EVAL_SEEDS = range(10_000, 10_100)


def success_rate(model, norm):
    env = gym.make(ENV_ID)
    ok = 0
    for seed in EVAL_SEEDS:
        obs, _ = env.reset(seed=seed)
        truncated = False
        while not truncated:
            action, _ = model.predict(norm.normalize_obs(obs), deterministic=True)
            obs, _, _, truncated, info = env.step(action)
        ok += info["is_success"]
    return ok / len(EVAL_SEEDS)


@pytest.mark.slow
def test_sb3_her_sac_solves_reach():
    torch.set_num_threads(1)
    env = VecNormalize(DummyVecEnv([lambda: gym.make(ENV_ID)]), norm_reward=False)
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        learning_starts=1000,
        gamma=0.95,
        learning_rate=1e-3,
        batch_size=256,
        policy_kwargs=dict(net_arch=[64, 64], n_critics=1),
        seed=0,
        device="cpu",
    )
    start = time.perf_counter()
    model.learn(TRAIN_STEPS)
    rate = success_rate(model, env)
    print(f"SB3 SAC+HER on {ENV_ID}: {TRAIN_STEPS} steps in {time.perf_counter() - start:.0f} s, success {rate:.2f}")
    assert rate >= 0.9
