#!/usr/bin/env bash
# How a trained Rapier policy's return depends on the solver's substeps per physics step
# (`swarmrl eval --rapier-substeps N`; a run trains at its run.rapier_substeps, by default 4).
# The physics step and frame skip stay as the env defines them; only Rapier's internal
# substepping changes. A result that moves with the substeps is partly the integrator's.
#   bash benches/substep_sensitivity.sh RUN_DIR... [-- SUBSTEPS...]
# Prints one markdown row per run: deterministic evaluation over 3 episodes, seed 0.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${SWARMRL_BIN:-target/release/swarmrl}
[ -n "${SWARMRL_BIN:-}" ] || cargo build --release --quiet
runs=(); subs=(1 4 16 64)
while [ $# -gt 0 ]; do
  if [ "$1" = -- ]; then shift; subs=("$@"); break; fi
  runs+=("$1"); shift
done
printf '| run |'; for s in "${subs[@]}"; do printf ' %s substeps |' "$s"; done; echo
printf '|---|'; for _ in "${subs[@]}"; do printf -- '---|'; done; echo
for run in "${runs[@]}"; do
  printf '| %s |' "$run"
  for s in "${subs[@]}"; do
    "$BIN" eval --run "$run" --episodes 3 --seed 0 --rapier-substeps "$s" 2>/dev/null >/tmp/substeps.$$.json
    printf ' %s |' "$(python3 benches/eval_summary.py /tmp/substeps.$$.json)"
  done
  echo
done
rm -f /tmp/substeps.$$.json
