"""PPO on MuJoCo's own HalfCheetah-v5 with the settings of `benches/ppo_locomotion.sh`, through
Stable-Baselines3: how far PPO gets on MuJoCo's cheetah, at MuJoCo's 0.01 s step and frame skip
5, within the same env-step budget as swarmrl's cheetah runs. It is the reference for how much
of swarmrl's cheetah return comes from Rapier's integrator (docs/results.md, "Rapier's solver substeps").

Settings as ppo_locomotion.sh: 64 envs x 32-step rollouts, 5 epochs of 4 minibatches (512),
lr 3e-4 (fixed: SB3 has no adaptive-KL schedule), gamma 0.99, GAE 0.95, clip 0.2, [128, 128]
tanh, observation normalisation. Deterministic evaluation on 3 episodes at MuJoCo's 0.01 s step
and at a 4th and a 16th of it (frame skip 20 and 80, so that an env step stays 0.05 s), as
substep_sensitivity.sh scores swarmrl's policies at finer solver substeps.

    "$(bash benches/peers/setup.sh)/bin/python" benches/ppo_halfcheetah_mujoco.py [steps] [seed ...]
"""
import json
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

torch.set_num_threads(1)
steps = int(sys.argv[1]) if len(sys.argv) > 1 else 500_000
seeds = [int(s) for s in sys.argv[2:]] or [1, 2, 3]
for seed in seeds:
    venv = VecNormalize(make_vec_env("HalfCheetah-v5", n_envs=64, seed=seed), norm_reward=False)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=32,
        batch_size=512,
        n_epochs=5,
        learning_rate=3e-4,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        max_grad_norm=0.5,
        policy_kwargs=dict(net_arch=[128, 128], activation_fn=torch.nn.Tanh),
        seed=seed,
        device="cpu",
        verbose=0,
    )
    t = time.time()
    model.learn(total_timesteps=steps)
    wall = time.time() - t
    evals = {}
    for k in (1, 4, 16):
        env = gym.make("HalfCheetah-v5", frame_skip=5 * k)
        env.unwrapped.model.opt.timestep = 0.01 / k
        returns = []
        for ep in range(3):
            obs, _ = env.reset(seed=1000 + ep)
            done, ret = False, 0.0
            while not done:
                o = venv.normalize_obs(obs[None].astype(np.float32))
                a, _ = model.predict(o, deterministic=True)
                obs, r, term, trunc, _ = env.step(a[0])
                ret += r
                done = term or trunc
            returns.append(ret)
        evals[f"step 0.01/{k}"] = round(float(np.mean(returns)), 1)
    print(json.dumps({"seed": seed, "steps": steps, "wall_s": round(wall, 1), "eval": evals}), flush=True)
