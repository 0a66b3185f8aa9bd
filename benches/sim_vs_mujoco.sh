#!/usr/bin/env bash
# The native physics beside MuJoCo on this machine, in one run: swarmrl's `cargo bench --bench
# sim` (1 and 2 threads, 1 to 16384 worlds), MuJoCo's raw mj_step loop through its Python
# bindings (one process per core) and Gymnasium's v5 envs, all at the models' own timestep and
# frame skip with uniform random controls; then the ratios per core.
#   bash benches/sim_vs_mujoco.sh            # PEER_PYTHON=... to use an existing venv with mujoco
#   SECS=3 MAX_WORLDS=4096 bash benches/sim_vs_mujoco.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PEER_PYTHON:-$(bash benches/peers/setup.sh)/bin/python}
SECS=${SECS:-3}
echo "machine: $(lscpu | sed -n 's/^Model name: *//p') ($(nproc) cores); commit $(git rev-parse --short HEAD)"
ours=$(mktemp)
cargo bench --bench sim -- --seconds 1 --max-worlds "${MAX_WORLDS:-16384}" | tee "$ours"
echo
printf '%-8s %12s %12s %12s %14s %14s %10s %10s\n' robot mujoco_1core mujoco_2proc gym_v5 ours_1thread ours_2thread ratio_1 ratio_2
for r in cheetah hopper ant; do
  one=$("$PY" benches/peers/mujoco_raw_rate.py "$r" "$SECS" 2>/dev/null)
  a=$(mktemp); b=$(mktemp)
  "$PY" benches/peers/mujoco_raw_rate.py "$r" "$SECS" >"$a" 2>/dev/null &
  "$PY" benches/peers/mujoco_raw_rate.py "$r" "$SECS" >"$b" 2>/dev/null
  wait
  two=$(( $(cat "$a") + $(cat "$b") ))
  gym=$("$PY" benches/peers/gym_v5_rate.py "$r" "$SECS" 2>/dev/null)
  # Our best rate over batch sizes at 1 and at 2 threads.
  o1=$(awk -v r="$r" '$1==r && $2==1 {if ($4>m) m=$4} END {printf "%.0f", m}' "$ours")
  o2=$(awk -v r="$r" '$1==r && $2==2 {if ($4>m) m=$4} END {printf "%.0f", m}' "$ours")
  printf '%-8s %12s %12s %12s %14s %14s %10.2f %10.2f\n' "$r" "$one" "$two" "$gym" "$o1" "$o2" \
    "$(awk -v a="$o1" -v b="$one" 'BEGIN {print a / b}')" "$(awk -v a="$o2" -v b="$two" 'BEGIN {print a / b}')"
done
