#!/usr/bin/env bash
# One variant of PPO's Pendulum recipe (configs/pendulum_ppo_sb3.toml with the given --set
# overrides) over seeds, with gSDE and without, each run's exported policy scored
# deterministically in Gymnasium's Pendulum-v1 on the benchmark's 20 episodes (reset seeds
# 1000–1019, benches/peers/gym_eval_policy.py) after 200k, 500k and 1M env steps, each budget its
# own run as in benches/ppo_vs_sb3_pendulum.sh. Appends one JSON line per run to
# $OUT/NAME.jsonl and prints the mean ± population std over seeds per arm and budget, then
# each seed's return.
# ARMS ("true false": gSDE on, off) and BUDGETS ("200000 500000 1000000") narrow the grid.
#   [SEEDS="0 1 2 3 4 5 6 7 8 9"] [ARMS=...] [BUDGETS=...] [OUT=runs/ppo-variants] [BIN=...] \
#     bash benches/ppo_pendulum_variant.sh NAME [--set key=value ...]
#   e.g. bash benches/ppo_pendulum_variant.sh joint-env-stop03 --set ppo.vf_coef=1 \
#     --set ppo.grad_clip=joint --set ppo.mean_units=env --set ppo.target_kl=0.03
set -euo pipefail
cd "$(dirname "$0")/.."
name=${1:?usage: ppo_pendulum_variant.sh NAME [--set key=value ...]}
shift
PY="$(bash benches/peers/setup.sh)/bin/python"
if [ -z "${BIN:-}" ]; then
  cargo build --release --quiet
  BIN=target/release/swarmrl
fi
out=${OUT:-runs/ppo-variants}
mkdir -p "$out/runs"
res="$out/$name.jsonl"
: >"$res"
for seed in ${SEEDS:-0 1 2 3 4 5 6 7 8 9}; do
  for sde in ${ARMS:-true false}; do
    for budget in ${BUDGETS:-200000 500000 1000000}; do
      dir="$out/runs/$name-$sde-$seed-$budget"
      "$BIN" ppo --env pendulum --config configs/pendulum_ppo_sb3.toml --envs 1024 \
        --steps "$budget" --seed "$seed" --device cpu --force --out "$dir" \
        --set run.log_interval=100000000 --set run.checkpoint_every=0 \
        --set ppo.use_sde="$sde" "$@" >"$dir.log" 2>&1
      gym=$("$PY" benches/peers/gym_eval_policy.py "$dir/policy.safetensors" pendulum 20 1000)
      echo "{\"sde\": $sde, \"seed\": $seed, \"budget\": $budget, \"gym\": $gym}" >>"$res"
    done
  done
done
python3 - "$res" <<'PY'
import json, statistics as st, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
for sde in (True, False):
    if not any(r["sde"] == sde for r in rows):
        continue
    cells = []
    for b in (200000, 500000, 1000000):
        v = [r["gym"]["mean"] for r in rows if r["sde"] == sde and r["budget"] == b]
        cells.append(f"{st.mean(v):.1f} ± {st.pstdev(v):.1f}" if v else "—")
    print(f"{sys.argv[1]}: gSDE {'on ' if sde else 'off'} | " + " | ".join(cells))
    for b in (200000, 500000, 1000000):
        v = [f"{r['gym']['mean']:.1f}" for r in rows if r["sde"] == sde and r["budget"] == b]
        if v:
            print(f"  {b}: " + " ".join(v))
PY
