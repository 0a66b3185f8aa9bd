#!/usr/bin/env bash
# Stable-Baselines3 beside swarmrl on Pendulum, one after the other on the same machine:
# SAC (RL Zoo recipe, 20k steps) and PPO (1024 envs x 16 steps, [64, 64], 1M steps; 32 minibatches
# x 10 epochs as the peer script runs it, and RSL-RL's 4 x 5 on both sides).
# Prints the wall-clock, env steps/s and deterministic evaluation of each run.
#   [SEEDS="0 1 2"] bash benches/sb3_compare.sh [sac|ppo|all]   (PPO runs every seed in SEEDS)
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-all}
# The peer venv (benches/peers/setup.sh builds it on first use, then reuses it).
PY="$(bash benches/peers/setup.sh)/bin/python"
cargo build --release --quiet
BIN=target/release/swarmrl
out=$(mktemp -d)
timed() { local t0=$(date +%s.%N); "$@" >"$out/last.json" 2>"$out/last.err"; python3 -c "import sys; print(round(float(sys.argv[2]) - float(sys.argv[1]), 1))" "$t0" "$(date +%s.%N)"; }
if [ "$what" = sac ] || [ "$what" = all ]; then
  t=$(timed $BIN train --algo sac --env pendulum --steps 20000 --seed 0 --device cpu --out "$out/sac" --force)
  echo "swarmrl sac pendulum 20000 steps: wall=${t}s sps=$(python3 -c "print(round(20000 / $t))") eval=$(python3 benches/eval_summary.py "$out/sac/eval.json")"
  "$PY" benches/peers/sb3_sac.py sac 20000 0 2 | tail -1
fi
if [ "$what" = ppo ] || [ "$what" = all ]; then
  # Per seed, one after the other:
  #   as-sb3   swarmrl with SB3's settings: 32 minibatches x 10 epochs, lr fixed at 1e-3, no
  #            observation normaliser;
  #   4x5      the same but for RSL-RL's minibatching, 4 minibatches x 5 epochs;
  #   recipe   the pendulum config as it ships (adaptive-KL lr, running normaliser, 32 x 10);
  #   16x5     16 minibatches x 5 epochs with the adaptive-KL lr and no normaliser, for 1.5M
  #            steps: half the gradient work per sample, and half again as many samples;
  # then SB3 at 32 x 10 and at 4 x 5.
  for seed in ${SEEDS:-0}; do
    for variant in as-sb3 4x5 recipe 16x5; do
      steps=1000000
      case $variant in
        as-sb3) v=(--set ppo.target_kl=0 --set ppo.normalize_obs=false) ;;
        4x5) v=(--set ppo.target_kl=0 --set ppo.normalize_obs=false --set ppo.minibatches=4 --set ppo.epochs=5) ;;
        recipe) v=() ;;
        16x5) v=(--set ppo.normalize_obs=false --set ppo.minibatches=16 --set ppo.epochs=5); steps=1500000 ;;
      esac
      t=$(timed $BIN ppo --env pendulum --envs 1024 --steps "$steps" --seed "$seed" --device cpu "${v[@]}" --set run.log_interval=16384 --set run.eval_episodes=20 --out "$out/ppo-$variant-$seed" --force)
      echo "swarmrl ppo pendulum 1024 envs x 16, $steps steps, $variant, seed $seed: wall=${t}s sps=$(python3 -c "print(round($steps / $t))") eval=$(python3 benches/eval_summary.py "$out/ppo-$variant-$seed/eval.json")"
    done
    "$PY" benches/sb3_ppo_seeds.py 1024 16 1000000 "$seed" | tail -1
    "$PY" benches/sb3_ppo_seeds.py 1024 16 1000000 "$seed" 4 5 | tail -1
  done
fi
