#!/usr/bin/env bash
# The fine-tune stage on the native cheetah: PPO pretrained on the nominal robot and over
# randomised physics (preset `default`, ±30% mass, friction 0.6–1.2, extra damping, ±25% gain,
# observation noise, 0–1 step latency), then, on the `shifted` cheetah ("the real robot"), SAC
# from scratch against SAC fine-tuned from the randomised PPO, for STEPS real steps, each scored
# deterministically on 10 episodes every 5000 real steps.
#   bash benches/finetune_cheetah.sh [SEEDS] [STEPS] [OUT]   (defaults "1 2 3", 50000, runs/finetune-cheetah)
# PPO at benches/ppo_locomotion.sh's settings (64 envs × 32 steps, [128, 128] tanh), 1M steps.
# SAC at its defaults (lr 3e-4, 5000 uniform warm-up steps from scratch); the fine-tune at
# finetune.lr = 3e-4, SAC's own rate for the robots (the 1e-3 default is RL Zoo's pendulum rate).
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-1 2 3}
steps=${2:-50000}
out=${3:-runs/finetune-cheetah}
[ -n "${SWARMRL_BIN:-}" ] || cargo build --release --quiet
BIN=${SWARMRL_BIN:-target/release/swarmrl}
mkdir -p "$out"
for seed in $seeds; do
  d="$out/seed$seed"
  mkdir -p "$d"
  for preset in none default; do
    [ -f "$d/ppo_$preset/eval.json" ] || "$BIN" ppo --env cheetah --envs 64 --steps 1000000 \
      --seed "$seed" --device cpu --force --out "$d/ppo_$preset" \
      --set ppo.rollout=32 --set ppo.epochs=5 --set ppo.minibatches=4 --set ppo.hidden=[128,128] \
      --set ppo.gamma=0.99 --set ppo.lr=3e-4 --set run.log_interval=20480 --set run.eval_episodes=5 \
      --set run.checkpoint_every=0 --set run.env_preset=$preset >"$d/ppo_$preset.log" 2>&1
  done
  es=$(( seed ^ 0x5eede7a100000000 ))
  "$BIN" eval --run "$d/ppo_none" --preset shifted --episodes 10 --seed "$es" >"$d/zero_shot_nominal.json"
  [ -f "$d/full/comparison.json" ] || "$BIN" finetune --from "$d/ppo_default" --seed "$seed" \
    --steps "$steps" --device cpu --out "$d/full" --force \
    --set run.eval_episodes=10 --set finetune.eval_episodes=10 --set finetune.eval_every=5000 \
    --set finetune.lr=3e-4 --set run.log_interval=5000 --set run.checkpoint_every=0 >"$d/full.log" 2>&1
  # The same fine-tune anchored to the pretrained policy (β₀ = 10 decaying over 20000 actor
  # updates) after 10000 critic updates on the sim data instead of 2000, for 20000 real steps.
  [ -f "$d/anchored/comparison.json" ] || "$BIN" finetune --from "$d/ppo_default" --seed "$seed" \
    --steps 20000 --device cpu --out "$d/anchored" --force \
    --set run.eval_episodes=10 --set finetune.eval_episodes=10 --set finetune.eval_every=5000 \
    --set finetune.lr=3e-4 --set run.log_interval=5000 --set run.checkpoint_every=0 \
    --set finetune.scratch=false --set finetune.bc_weight=10 --set finetune.bc_decay=20000 \
    --set finetune.critic_pretrain=10000 >"$d/anchored.log" 2>&1
  # Anchored ten times as strongly, after 5000 critic-only real updates instead of 800.
  [ -f "$d/anchored_strong/comparison.json" ] || "$BIN" finetune --from "$d/ppo_default" --seed "$seed" \
    --steps 20000 --device cpu --out "$d/anchored_strong" --force \
    --set run.eval_episodes=10 --set finetune.eval_episodes=10 --set finetune.eval_every=5000 \
    --set finetune.lr=3e-4 --set run.log_interval=5000 --set run.checkpoint_every=0 \
    --set finetune.scratch=false --set finetune.bc_weight=100 --set finetune.bc_decay=20000 \
    --set finetune.critic_pretrain=10000 --set finetune.critic_warmup=5000 >"$d/anchored_strong.log" 2>&1
done
python3 benches/finetune_table.py "$out" --budgets 20000,50000
