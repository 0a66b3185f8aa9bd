#!/usr/bin/env bash
# SAC against TD3 on `ant` at equal env steps, one run per seed each,
# with the MuJoCo-style recipe (lr 3e-4, batch 256, [256, 256], tau 0.005, gamma 0.99) and 10k
# random steps before learning. Draws both return curves and prints the final deterministic
# returns and the env steps each algorithm needs to reach TD3's final training return.
#   [SWARMRL_BIN=FILE] bash benches/sac_vs_td3_ant.sh [STEPS] [SEEDS] [OUT]
#   (defaults 1000000, "1", runs/sac-vs-td3-ant)
# At about 140 env steps/s with one update per step on the 2-core reference machine, 1M steps
# take two hours per run.
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-1000000}
seeds=${2:-1}
out=${3:-runs/sac-vs-td3-ant}
# SWARMRL_BIN runs a copy of the binary instead, so that rebuilding during these hours-long runs
# does not change the code under them.
if [ -n "${SWARMRL_BIN:-}" ]; then
  BIN=$SWARMRL_BIN
else
  cargo build --release --quiet
  BIN=target/release/swarmrl
fi
mkdir -p "$out"
interval=$(( steps / 100 > 1000 ? steps / 100 : 1000 ))
common=(--env ant --steps "$steps" --device cpu --set run.eval_episodes=10 --set "run.log_interval=$interval")
# A finished run of at least STEPS is kept; a shorter finished run is extended to STEPS, and an
# interrupted one resumes, both from their last checkpoint.
run() {
  local name=$1; shift
  local done_steps
  done_steps=$(awk '/^\[/ { sec = $0 } sec == "[run]" && /^steps = / { print $3 }' "$out/$name/config.toml" 2>/dev/null || true)
  # eval.json older than the newest checkpoint belongs to a total an extension went past.
  local newest
  newest=$(ls -t "$out/$name"/checkpoints/* 2>/dev/null | head -1 || true)
  if [ -f "$out/$name/eval.json" ] && [ "${done_steps:-0}" -ge "$steps" ] \
      && { [ -z "$newest" ] || [ "$out/$name/eval.json" -nt "$newest" ]; }; then
    return
  fi
  if [ -d "$out/$name/checkpoints" ]; then
    "$BIN" resume "$out/$name" --device cpu --steps "$steps" >>"$out/$name.log" 2>&1
  else
    "$BIN" train "$@" "${common[@]}" --out "$out/$name" --force >"$out/$name.log" 2>&1
  fi
}
for seed in $seeds; do
  run "sac-$seed" --algo sac --seed "$seed" --set sac.learning_starts=10000
  run "td3-$seed" --algo td3 --seed "$seed" --set td3.learning_starts=10000
done
sac_runs=(); td3_runs=()
for seed in $seeds; do sac_runs+=("$out/sac-$seed"); td3_runs+=("$out/td3-$seed"); done
"$BIN" plot "${sac_runs[@]}" "${td3_runs[@]}" --compare --metric episode_return --out "$out/return.png"
python3 benches/sac_vs_td3_table.py "$out" $seeds
