# Env-steps/s of Gymnasium's own v5 env for one robot on one core, random actions, resetting
# on termination: the env-level peer of swarmrl's native envs.
# Usage: python gym_v5_rate.py cheetah|hopper|ant [seconds]
import sys, time, gymnasium as gym
name = sys.argv[1]; secs = float(sys.argv[2]) if len(sys.argv) > 2 else 5.0
env_id, kwargs = {"cheetah": ("HalfCheetah-v5", {}), "hopper": ("Hopper-v5", {}),
                  "ant": ("Ant-v5", {"include_cfrc_ext_in_observation": False})}[name]
env = gym.make(env_id, **kwargs); env.reset(seed=0); env.action_space.seed(0)
n = 0; t0 = time.perf_counter()
while time.perf_counter() - t0 < secs:
    for _ in range(100):
        _, _, te, tr, _ = env.step(env.action_space.sample())
        n += 1
        if te or tr:
            env.reset()
print(f"{n / (time.perf_counter() - t0):.0f}")
