"""Scores a swarmrl policy.safetensors in Gymnasium's own env (Pendulum-v1 or a v5 robot) with
numpy only: the observation normaliser, the MLP, the squash (tanh, or a clip to [-1, 1]) and
the action scaling, exactly as the file's metadata describes them (README, "Deploying a
policy"), with the last actions sent appended to Gymnasium's observation where the policy
observes them. Prints one JSON line: the
mean and std of the deterministic episode returns.

    python gym_eval_policy.py POLICY.safetensors pendulum|cheetah|hopper|ant [episodes] [seed]
"""
import json
import sys

import gymnasium as gym
import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file

path, robot = sys.argv[1], sys.argv[2]
episodes = int(sys.argv[3]) if len(sys.argv) > 3 else 10
seed = int(sys.argv[4]) if len(sys.argv) > 4 else 0
env_id, kwargs = {"pendulum": ("Pendulum-v1", {}),
                  "cheetah": ("HalfCheetah-v5", {}), "hopper": ("Hopper-v5", {}),
                  "ant": ("Ant-v5", {"include_cfrc_ext_in_observation": False})}[robot]

state = load_file(path)
with safe_open(path, "np") as f:
    meta = f.metadata()
act = {"relu": lambda x: np.maximum(x, 0), "tanh": np.tanh,
       "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0))),
       "identity": lambda x: x}[meta["activation"]]
layers = sum(1 for k in state if k.split(".")[0].isdigit() and k.endswith(".weight"))
scale = np.array(json.loads(meta["action_scale"]), dtype=np.float32)
bias = np.array(json.loads(meta["action_bias"]), dtype=np.float32)
last_actions = int(meta.get("obs_last_actions", "0"))
squash = {"tanh": np.tanh, "clip": lambda x: np.clip(x, -1, 1)}[meta.get("squash", "tanh")]


def policy(obs):
    x = obs.astype(np.float32)
    if "obs_mean" in state:
        x = np.clip((x - state["obs_mean"]) / np.sqrt(state["obs_var"] + 1e-8), -10, 10)
    for l in range(layers):
        x = x @ state[f"{2 * l}.weight"].T + state[f"{2 * l}.bias"]
        if l < layers - 1:
            x = act(x)
    return squash(x[: len(scale)]) * scale + bias


env = gym.make(env_id, **kwargs)
returns = []
for ep in range(episodes):
    obs, _ = env.reset(seed=seed + ep)
    total, done = 0.0, False
    # The last actions sent, newest first, zero before the first.
    sent = np.zeros((last_actions, len(scale)), dtype=np.float32)
    while not done:
        action = policy(np.concatenate([obs.astype(np.float32), sent.ravel()]))
        sent = np.concatenate([action[None], sent[:-1]]) if last_actions else sent
        obs, reward, terminated, truncated, _ = env.step(action)
        total += reward
        done = terminated or truncated
    returns.append(total)
print(json.dumps({"env": env_id, "episodes": episodes, "mean": float(np.mean(returns)),
                  "std": float(np.std(returns)), "returns": [round(r, 2) for r in returns]}))
