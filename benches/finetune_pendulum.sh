#!/usr/bin/env bash
# The fine-tune stage on the shifted pendulum, five seeds: PPO pretrained on the nominal env and
# over randomised physics (preset `default`), their zero-shot returns on `shifted`, SAC from
# scratch, SAC fine-tuned from the randomised PPO, and the ablation that drops one piece of the
# fine-tune at a time, with the stabilisers of many updates per real step (LayerNorm critics,
# REDQ's ensemble). Every policy is scored deterministically on 50 episodes every 500 real
# steps (`eval_curve.json`); benches/finetune_table.py prints the tables at 2000, 4000 and 6000
# real steps and draws the curves. ONLY (comma-separated names) runs `full` and just those.
# Most ablations drop or add one piece to the fine-tune as it was before its actor stepped at a
# tenth of the critics' rate with four updates per real step (`one_rate_utd1`), so each of them
# sets finetune.actor_lr=0 (the actor at the critics' rate) and finetune.utd=1 to run against it.
# LAST_ACTIONS=k has both PPO runs observe their last k sent actions
# (randomize.obs_last_actions); every fine-tune and SAC from scratch inherit them.
#   bash benches/finetune_pendulum.sh [SEEDS] [OUT]     (defaults "1 2 3 4 5" and runs/finetune-bench)
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-1 2 3 4 5}
out=${2:-runs/finetune-bench}
[ -n "${SWARMRL_BIN:-}" ] || cargo build --release --quiet
BIN=${SWARMRL_BIN:-target/release/swarmrl}
last_actions=${LAST_ACTIONS:-0}
mkdir -p "$out"
eval_sets=(--set run.eval_episodes=50 --set finetune.eval_episodes=50 --set finetune.eval_every=500)
for seed in $seeds; do
  d="$out/seed$seed"
  mkdir -p "$d"
  for preset in none default; do
    [ -f "$d/ppo_$preset/eval.json" ] || "$BIN" ppo --env pendulum --seed "$seed" --device cpu \
      --set run.env_preset=$preset --set randomize.obs_last_actions="$last_actions" \
      --out "$d/ppo_$preset" --force >"$d/ppo_$preset.log" 2>&1
  done
  # The evaluation seed of the fine-tune's own zero-shot number (env::eval_seed).
  es=$(( seed ^ 0x5eede7a100000000 ))
  "$BIN" eval --run "$d/ppo_none" --preset shifted --episodes 50 --seed "$es" >"$d/zero_shot_nominal.json"
  ft() { local name=$1; shift
    if [ -n "${ONLY:-}" ] && [ "$name" != full ] && [[ ",$ONLY," != *",$name,"* ]]; then return; fi
    [ -f "$d/$name/comparison.json" ] || "$BIN" finetune --from "$d/ppo_default" --seed "$seed" \
      --device cpu "${eval_sets[@]}" "$@" --out "$d/$name" --force >"$d/$name.log" 2>&1; }
  ft full
  ft one_rate_utd1 --set finetune.scratch=false --set finetune.actor_lr=0 --set finetune.utd=1
  ft no_sim_data --set finetune.scratch=false --set finetune.sim_steps=0 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft no_critic_pretrain --set finetune.scratch=false --set finetune.critic_pretrain=0 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft sim_pretrain_only --set finetune.scratch=false --set finetune.sim_fraction=0 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft policy_sim_actions --set finetune.scratch=false --set finetune.sim_random_envs=0 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft short_critic_warmup --set finetune.scratch=false --set finetune.critic_warmup=200 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft with_bc --set finetune.scratch=false --set finetune.bc_weight=10 --set finetune.bc_decay=6000 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft bc_real --set finetune.scratch=false --set finetune.bc_weight=10 --set finetune.bc_decay=6000 \
    --set finetune.sim_fraction=0 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft bc_short --set finetune.scratch=false --set finetune.bc_weight=10 --set finetune.bc_decay=2000 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft warmup2000 --set finetune.scratch=false --set finetune.critic_warmup=2000 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft alpha0001 --set finetune.scratch=false --set finetune.init_alpha=0.001 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft alpha0001_warmup2000 --set finetune.scratch=false --set finetune.init_alpha=0.001 \
    --set finetune.critic_warmup=2000 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft actor_lr3e4 --set finetune.scratch=false --set finetune.actor_lr=3e-4 \
    --set finetune.utd=1
  ft actor_lr1e4 --set finetune.scratch=false --set finetune.actor_lr=1e-4 \
    --set finetune.utd=1
  ft actor_lr5e5 --set finetune.scratch=false --set finetune.actor_lr=5e-5 \
    --set finetune.utd=1
  ft actor_lr1e4_warmup2000 --set finetune.scratch=false --set finetune.actor_lr=1e-4 \
    --set finetune.critic_warmup=2000 \
    --set finetune.utd=1
  ft actor_lr1e4_sim025 --set finetune.scratch=false --set finetune.actor_lr=1e-4 \
    --set finetune.sim_fraction=0.25 \
    --set finetune.utd=1
  ft actor_lr1e4_utd2 --set finetune.scratch=false --set finetune.actor_lr=1e-4 --set finetune.utd=2
  ft utd2 --set finetune.scratch=false --set finetune.utd=2 \
    --set finetune.actor_lr=0
  ft actor_lr1e4_utd4 --set finetune.scratch=false --set finetune.actor_lr=1e-4 --set finetune.utd=4
  ft actor_lr3e4_utd2 --set finetune.scratch=false --set finetune.actor_lr=3e-4 --set finetune.utd=2
  ft actor_lr1e4_alpha0001 --set finetune.scratch=false --set finetune.actor_lr=1e-4 \
    --set finetune.init_alpha=0.001 \
    --set finetune.utd=1
  ft bc2 --set finetune.scratch=false --set finetune.bc_weight=2 --set finetune.bc_decay=6000 \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft alpha0001_warmup2000_actor_lr3e4 --set finetune.scratch=false --set finetune.init_alpha=0.001 \
    --set finetune.critic_warmup=2000 --set finetune.actor_lr=3e-4 \
    --set finetune.utd=1
  ft layer_norm --set finetune.scratch=false --set sac.layer_norm=true \
    --set finetune.actor_lr=0 --set finetune.utd=1
  ft utd4 --set finetune.scratch=false --set finetune.utd=4 \
    --set finetune.actor_lr=0
  ft utd4_layer_norm --set finetune.scratch=false --set finetune.utd=4 --set sac.layer_norm=true \
    --set finetune.actor_lr=0
  ft utd4_redq5 --set finetune.scratch=false --set finetune.utd=4 --set finetune.critics=5 \
    --set finetune.actor_lr=0
done
python3 benches/finetune_table.py "$out"
