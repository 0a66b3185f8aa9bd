#!/usr/bin/env bash
# PPO on the native robots, 3 seeds each: return against env steps and against wall-clock,
# mean ± std over the seeds (swarmrl plot), and each seed's final deterministic evaluation,
# here and in Gymnasium's own v5 env through policy.safetensors and numpy
# (benches/peers/gym_eval_policy.py; PEER_PYTHON=... to use an existing venv with gymnasium,
# mujoco and safetensors). ENV_SUFFIX=-rapier runs the Rapier fallback instead.
#   bash benches/ppo_locomotion.sh [cheetah_steps] [ant_steps] [hopper_steps]
# Settings in the manner of RSL-RL's locomotion configs scaled to a 2-core machine: 64 envs ×
# 32-step rollouts, 5 epochs of 4 minibatches, adaptive-KL lr from 3e-4, [128, 128] tanh.
set -euo pipefail
cd "$(dirname "$0")/.."
cheetah_steps=${1:-1000000}
ant_steps=${2:-500000}
hopper_steps=${3:-0}
cargo build --release --quiet
PY=${PEER_PYTHON:-$(bash benches/peers/setup.sh)/bin/python}
BIN=target/release/swarmrl
out=${OUT:-runs/ppo-locomotion}
mkdir -p "$out"
for robot in cheetah ant hopper; do
  env="$robot${ENV_SUFFIX:-}"
  steps=$cheetah_steps; [ "$robot" = ant ] && steps=$ant_steps; [ "$robot" = hopper ] && steps=$hopper_steps
  [ "$steps" -gt 0 ] || continue
  dirs=()
  for seed in 1 2 3; do
    dir="$out/$env-$seed"
    $BIN ppo --env "$env" --envs 64 --steps "$steps" --seed "$seed" --device cpu --force --out "$dir" \
      --set ppo.rollout=32 --set ppo.epochs=5 --set ppo.minibatches=4 --set ppo.hidden=[128,128] \
      --set ppo.gamma=0.99 --set ppo.lr=3e-4 --set run.log_interval=20480 --set run.eval_episodes=5 \
      --set run.checkpoint_every=0 >"$dir.eval.json" 2>"$dir.log"
    wall=$(python3 -c "import json; r=[json.loads(l) for l in open('$dir/metrics.jsonl')]; print(round(r[-1]['wall_s'], 1))")
    "$PY" benches/peers/gym_eval_policy.py "$dir/policy.safetensors" "$robot" 10 "$seed" >"$dir.gym.json" 2>/dev/null
    echo "ppo $env seed $seed: $steps steps in ${wall}s, eval $(python3 benches/eval_summary.py "$dir/eval.json"), in Gymnasium $(python3 benches/eval_summary.py "$dir.gym.json")"
    dirs+=("$dir")
  done
  $BIN plot "${dirs[@]}" --metric eval_return --out "$out/$env-return-vs-steps.png"
  $BIN plot "${dirs[@]}" --metric eval_return --x wall_s --out "$out/$env-return-vs-wall.png"
done
