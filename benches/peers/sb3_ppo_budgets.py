"""Stable-Baselines3 PPO on Pendulum-v1 at the side-by-side's settings (gamma 0.9, lambda 0.95,
lr 1e-3, [64, 64], 10 epochs of N_ENVS * N_STEPS / 32, clip 0.2, no entropy bonus: RL Zoo's
Pendulum-v1 entry at a massively parallel scale), with gSDE (sde_sample_freq 4, as RL Zoo) or
without. The deterministic policy is scored in Gymnasium's Pendulum-v1 when the first rollout
after each budget begins (the update on the rollout that reached it done), on the episodes
benches/peers/gym_eval_policy.py plays with the same seed: reset(seed=EVAL_SEED + episode).
Prints one JSON line per budget, then one with the training time (evaluations excluded).
With STAGGER=1 in the environment, each env starts a random number of steps into its first
episode, as swarmrl's `ppo.stagger_episodes` (RSL-RL's init_at_random_ep_len): k_i drawn
uniformly from {0, ..., 199} by NumPy's generator seeded with SEED, and set as the elapsed steps
of each env's TimeLimit once `learn` has reset the envs.
   [STAGGER=1] python sb3_ppo_budgets.py N_ENVS N_STEPS SEED SDE(0|1) EPISODES EVAL_SEED BUDGET...
"""
import os
import json
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

n_envs, n_steps, seed, sde, episodes, eval_seed = (int(a) for a in sys.argv[1:7])
budgets = sorted(int(b) for b in sys.argv[7:])
torch.set_num_threads(2)


def score(model):
    env = gym.make("Pendulum-v1")
    returns = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=eval_seed + ep)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += reward
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns)), float(np.std(returns))


class AtBudgets(BaseCallback):
    def __init__(self):
        super().__init__()
        self.pending = list(budgets)
        self.eval_s = 0.0

    def report(self):
        t = time.time()
        mean, std = score(self.model)
        self.eval_s += time.time() - t
        print(json.dumps({"budget": self.pending.pop(0), "steps": self.num_timesteps,
                          "mean": mean, "std": std}), flush=True)

    def _on_training_start(self):
        if os.environ.get("STAGGER") == "1":
            starts = np.random.default_rng(seed).integers(0, 200, n_envs)
            for e, k in zip(self.training_env.envs, starts):
                while not isinstance(e, gym.wrappers.TimeLimit):
                    e = e.env
                assert e._max_episode_steps == 200
                e._elapsed_steps = int(k)

    def _on_rollout_start(self):
        while self.pending and self.num_timesteps >= self.pending[0]:
            self.report()

    def _on_step(self):
        return True


env = make_vec_env("Pendulum-v1", n_envs=n_envs, seed=seed)
kw = dict(use_sde=True, sde_sample_freq=4) if sde else {}
model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=max(64, n_envs * n_steps // 32),
            gae_lambda=0.95, gamma=0.9, n_epochs=10, ent_coef=0.0, learning_rate=1e-3,
            clip_range=0.2, policy_kwargs=dict(net_arch=[64, 64]), verbose=0, seed=seed, **kw)
cb = AtBudgets()
t = time.time()
model.learn(budgets[-1], callback=cb)
train_s = time.time() - t - cb.eval_s
while cb.pending:
    cb.report()
print(json.dumps({"steps": model.num_timesteps, "train_s": train_s,
                  "sps": model.num_timesteps / train_s}), flush=True)
