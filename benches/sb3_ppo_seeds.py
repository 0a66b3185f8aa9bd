"""Stable-Baselines3 PPO on Pendulum-v1 with the settings of benches/peers/sb3_ppo.py (gSDE,
gamma 0.9, lambda 0.95, lr 1e-3, [64, 64], 10 epochs, minibatch = rollout / 32) and a seed
argument, so that benches/sb3_compare.sh can run both sides on the same seeds. MINIBATCHES and
EPOCHS (default 32 and 10) change the minibatching, for the side-by-side of RSL-RL's 4 x 5.
   python sb3_ppo_seeds.py N_ENVS N_STEPS TOTAL SEED [MINIBATCHES EPOCHS]"""
import sys
import time

import gymnasium as gym
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

n_envs, n_steps, total, seed = (int(a) for a in sys.argv[1:5])
minibatches, epochs = (int(a) for a in (sys.argv[5:7] or ["32", "10"]))
torch.set_num_threads(2)
env = make_vec_env("Pendulum-v1", n_envs=n_envs, seed=seed)
model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=max(64, n_envs * n_steps // minibatches),
            gae_lambda=0.95, gamma=0.9, n_epochs=epochs, ent_coef=0.0, learning_rate=1e-3,
            clip_range=0.2, use_sde=True, sde_sample_freq=4, policy_kwargs=dict(net_arch=[64, 64]),
            verbose=0, seed=seed)
t = time.time()
model.learn(total)
dt = time.time() - t
r, s = evaluate_policy(model, gym.make("Pendulum-v1"), n_eval_episodes=20, deterministic=True)
print(f"sb3 ppo n_envs={n_envs} n_steps={n_steps} {minibatches}x{epochs} total={total} seed={seed} wall={dt:.1f}s "
      f"sps={total / dt:.0f} eval={r:.1f}+-{s:.1f}")
