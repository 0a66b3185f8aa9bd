#!/usr/bin/env bash
# SAC from scratch on the native cheetah, nominal and shifted ("the real robot": heavier, weaker
# motors, more damping, less grip, observation noise σ 0.01, one step of action latency), and
# shifted without its latency, to see which part of the shift holds SAC back, and shifted with
# the last sent action in the observation (randomize.obs_last_actions = 1), the remedy for its
# latency. SAC at the
# fine-tune's scratch settings (lr 3e-4, 5000 uniform warm-up steps), STEPS env steps, then a
# deterministic evaluation on 20 episodes of the same env. Each run takes one core; two run
# side by side.
#   bash benches/sac_cheetah_shift.sh [SEEDS] [STEPS] [OUT]   (defaults "1", 50000, runs/sac-cheetah-shift)
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-1}
steps=${2:-50000}
out=${3:-runs/sac-cheetah-shift}
[ -n "${SWARMRL_BIN:-}" ] || cargo build --release --quiet
BIN=${SWARMRL_BIN:-target/release/swarmrl}
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
mkdir -p "$out"
run() { local name=$1 seed=$2; shift 2
  local d="$out/$name-$seed"
  "$BIN" train --algo sac --env cheetah --steps "$steps" --seed "$seed" --device cpu --force \
    --out "$d" --set run.eval_episodes=20 --set run.checkpoint_every=0 --set run.log_interval=5000 \
    --set sac.lr=3e-4 --set sac.learning_starts=5000 "$@" >"$d.log" 2>&1
  python3 -c "import json,sys; e=json.load(open(sys.argv[1])); print(f'{sys.argv[2]} seed {sys.argv[3]}: {e[\"mean\"]:.0f} ± {e[\"std\"]:.0f}')" \
    "$d/eval.json" "$name" "$seed"
}
for seed in $seeds; do
  run nominal "$seed" &
  run shifted "$seed" --set run.env_preset=shifted
  wait
  run shifted_no_latency "$seed" --set run.env_preset=shifted --set 'randomize.latency=[0,0]' &
  run shifted_last_action "$seed" --set run.env_preset=shifted --set randomize.obs_last_actions=1
  wait
done
