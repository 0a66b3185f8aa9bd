#!/usr/bin/env bash
# SAC on Pendulum with and without gSDE (sac.use_sde, redrawn every 4 vector steps as RL Zoo's
# gSDE recipes do), interleaved per seed, at SAC's defaults otherwise: 20000 env steps, then a
# deterministic evaluation on 20 episodes. Prints one line per run: the evaluation and the
# training return logged at 3000, 5000 and 10000 steps.
#   [SEEDS="1 2 3"] [STEPS=20000] [OUT=runs/sac-sde-pendulum] bash benches/sac_sde_pendulum.sh
set -euo pipefail
cd "$(dirname "$0")/.."
[ -n "${SWARMRL_BIN:-}" ] || cargo build --release --quiet
BIN=${SWARMRL_BIN:-target/release/swarmrl}
out=${OUT:-runs/sac-sde-pendulum}
steps=${STEPS:-20000}
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
mkdir -p "$out"
for seed in ${SEEDS:-1 2 3}; do
  for v in plain sde; do
    d="$out/$v-$seed"
    extra=()
    [ "$v" = sde ] && extra=(--set sac.use_sde=true --set sac.sde_sample_freq=4)
    "$BIN" train --algo sac --env pendulum --steps "$steps" --seed "$seed" --device cpu --force \
      --out "$d" --set run.eval_episodes=20 --set run.checkpoint_every=0 "${extra[@]}" >"$d.log" 2>&1
    python3 - "$d" "$v" "$seed" <<'PY'
import json, sys
d, v, seed = sys.argv[1:]
m = [json.loads(l) for l in open(d + "/metrics.jsonl")]
e = json.load(open(d + "/eval.json"))
ret = {x["step"]: x.get("episode_return") for x in m}
curve = " ".join(f"{k}:{ret[k]:.0f}" for k in (3000, 5000, 10000) if ret.get(k) is not None)
print(f"{v} seed {seed}: eval {e['mean']:.1f} ± {e['std']:.1f}; training return {curve}; "
      f"{m[-1]['wall_s']:.0f} s")
PY
  done
done
