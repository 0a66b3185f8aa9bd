#!/usr/bin/env bash
# DDPG, TD3 and SAC on Pendulum with the RL Zoo recipes
# (configs/pendulum_*.toml), 20k steps (100 episodes), seeds 0, 1 and 2, each evaluated
# deterministically over 100 episodes. RL Zoo's published 20k-step scores: SAC −157 ± 89,
# TD3 −152 ± 90, DDPG −152 ± 94.
#   bash benches/pendulum_exercise1.sh [OUT]      (default runs/exercise1)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/exercise1}
cargo build --release --quiet
BIN=target/release/swarmrl
mkdir -p "$out"
echo "| algo | seed 0 | seed 1 | seed 2 | wall-clock per seed |"
echo "|---|---|---|---|---|"
for algo in ddpg td3 sac; do
  row="| $algo |"; walls=()
  for seed in 0 1 2; do
    dir="$out/$algo-$seed"
    s=$(date +%s.%N)
    "$BIN" train --algo "$algo" --env pendulum --steps 20000 --seed "$seed" --device cpu \
      --set run.eval_episodes=100 --set run.checkpoint_every=0 --out "$dir" --force >"$dir.log" 2>&1
    e=$(date +%s.%N)
    walls+=("$(python3 -c "print(round($e - $s))")")
    row="$row $(python3 benches/eval_summary.py "$dir/eval.json") |"
  done
  lo=$(printf '%s\n' "${walls[@]}" | sort -n | head -1); hi=$(printf '%s\n' "${walls[@]}" | sort -n | tail -1)
  echo "$row ${lo}–${hi} s |"
done
