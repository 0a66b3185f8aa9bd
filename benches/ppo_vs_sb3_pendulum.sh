#!/usr/bin/env bash
# PPO on Pendulum against Stable-Baselines3 at SB3's own settings (1024 envs × 16 steps, 10
# epochs of 32 minibatches, [64, 64], γ 0.9, λ 0.95, lr 1e-3), interleaved per seed: swarmrl
# (configs/pendulum_ppo_sb3.toml: SB3's clipped Gaussian, its σ₀, no normaliser, SB3's early
# stop at a KL of 0.03, and the envs' starts staggered over the 200-step episode) without gSDE
# and with it, then SB3 with gSDE and without (both with RL Zoo's sde_sample_freq 4; with
# STAGGER=1 SB3's envs start staggered too, benches/peers/sb3_ppo_budgets.py). Each run's deterministic policy is scored in Gymnasium's
# Pendulum-v1 after 200k, 500k and 1M env steps (whole rollouts: 212,992, 507,904 and
# 1,015,808), on the same 20 seeded episodes for both: swarmrl's through its exported
# policy.safetensors (benches/peers/gym_eval_policy.py), SB3's through model.predict. swarmrl runs each budget as its own seeded run: a run is deterministic and no
# setting depends on the budget, so it is the start of the longer one. Prints one JSON line per
# run and budget (also kept in $OUT/results.jsonl), then the mean ± std over seeds per system
# and budget and the throughput ratio (training only, evaluations excluded).
# SYSTEMS="swarmrl" or "sb3" runs one side only, appending to the same results.jsonl.
#   [SEEDS="0 1 2 3 4"] [SYSTEMS="swarmrl sb3"] [STAGGER=1] [OUT=runs/ppo-vs-sb3] [BIN=...] \
#     nice -n 10 bash benches/ppo_vs_sb3_pendulum.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY="$(bash benches/peers/setup.sh)/bin/python"
if [ -z "${BIN:-}" ]; then
  cargo build --release --quiet
  BIN=target/release/swarmrl
fi
out=${OUT:-runs/ppo-vs-sb3}
mkdir -p "$out"
res="$out/results.jsonl"
touch "$res"
budgets="200000 500000 1000000"
episodes=20
eval_seed=1000
systems=${SYSTEMS:-swarmrl sb3}
for seed in ${SEEDS:-0 1 2 3 4}; do
  for sde in 0 1; do
    [[ " $systems " == *" swarmrl "* ]] || continue
    v=(--set ppo.use_sde=false)
    [ "$sde" = 1 ] && v=(--set ppo.use_sde=true)
    for budget in $budgets; do
      dir="$out/swarmrl-sde$sde-$seed-$budget"
      $BIN ppo --env pendulum --config configs/pendulum_ppo_sb3.toml --envs 1024 --steps "$budget" \
        --seed "$seed" --device cpu --force --out "$dir" --set run.log_interval=100000000 \
        --set run.checkpoint_every=0 "${v[@]}" \
        >"$dir.log" 2>&1
      gym=$("$PY" benches/peers/gym_eval_policy.py "$dir/policy.safetensors" pendulum "$episodes" "$eval_seed")
      python3 - "$dir" "$gym" "$seed" "$budget" "$sde" >>"$res" <<'PY'
import json, sys
d, gym, seed, budget, sde = sys.argv[1:]
m = [json.loads(l) for l in open(d + "/metrics.jsonl")]
g = json.loads(gym)
print(json.dumps({"system": "swarmrl", "sde": sde == "1", "seed": int(seed), "budget": int(budget),
                  "steps": m[-1]["step"], "mean": g["mean"], "std": g["std"],
                  "train_s": m[-1]["wall_s"]}))
PY
      tail -1 "$res"
    done
  done
  for sde in 1 0; do
    [[ " $systems " == *" sb3 "* ]] || continue
    "$PY" benches/peers/sb3_ppo_budgets.py 1024 16 "$seed" "$sde" "$episodes" "$eval_seed" $budgets \
      2>"$out/sb3-$sde-$seed.log" | python3 -c "
import json, sys
rows = [json.loads(l) for l in sys.stdin]
for r in rows[:-1]:
    r.update(system='sb3', sde=bool($sde), seed=$seed)
    if r['budget'] == max(x['budget'] for x in rows[:-1]):
        r['train_s'] = rows[-1]['train_s']
    print(json.dumps(r))
" >>"$res"
    tail -3 "$res"
  done
done
python3 benches/ppo_vs_sb3_table.py "$res"
