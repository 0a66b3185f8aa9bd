#!/usr/bin/env bash
# TD3 against DDPG on `cheetah` at equal env steps, three seeds each,
# then the one-fix-at-a-time ablation on seed 1, all with TD3's critic (the action at the
# input): no fix, twin critics, twin + delayed actor, all three (= TD3). Prints a table of final
# deterministic returns and of the twin gap and critic-gradient variance late in training, and
# draws the curves into OUT/.
#   bash benches/td3_vs_ddpg.sh [STEPS] [OUT]      (defaults 60000 and runs/td3-vs-ddpg)
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-60000}
out=${2:-runs/td3-vs-ddpg}
cargo build --release --quiet
BIN=target/release/swarmrl
mkdir -p "$out"
# 10k random steps before learning (the recipes' 25k would leave little of a short budget).
common=(--env cheetah --steps "$steps" --device cpu --set run.eval_episodes=10 --set run.log_interval=2000)
run() { local name=$1; shift; [ -f "$out/$name/eval.json" ] || "$BIN" train "$@" "${common[@]}" --out "$out/$name" --force >"$out/$name.log" 2>&1; }
for seed in 1 2 3; do
  run "ddpg-$seed" --algo ddpg --seed "$seed" --set ddpg.learning_starts=10000
  run "td3-$seed" --algo td3 --seed "$seed" --set td3.learning_starts=10000
done
fixes=(--algo td3 --seed 1 --set td3.learning_starts=10000)
run ablation-none "${fixes[@]}" --set td3.twin=false --set td3.policy_delay=1 --set td3.target_noise=false
run ablation-twin "${fixes[@]}" --set td3.policy_delay=1 --set td3.target_noise=false
run ablation-twin-delay "${fixes[@]}" --set td3.target_noise=false
"$BIN" plot "$out"/ddpg-{1,2,3} --out "$out/ddpg-return.png"
"$BIN" plot "$out"/td3-{1,2,3} --out "$out/td3-return.png"
abl=("$out/ablation-none" "$out/ablation-twin" "$out/ablation-twin-delay" "$out/td3-1")
for m in episode_return critic_grad_norm_var; do
  "$BIN" plot "${abl[@]}" --compare --metric "$m" --out "$out/ablation-$m.png"
done
# A single critic has no twin gap.
"$BIN" plot "${abl[@]:1}" --compare --metric twin_gap --out "$out/ablation-twin_gap.png"
python3 benches/td3_vs_ddpg_table.py "$out"
