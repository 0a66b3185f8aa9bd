#!/usr/bin/env bash
# One critic update (forward, backward, Adam) at the shapes of benches/peers/torch_mlp.py:
# PyTorch on 2 threads beside swarmrl's CPU backend, and numpy/OpenBLAS's 4096×1024×1024
# product as the machine's GEMM ceiling for the large shape. The three alternate for ROUNDS
# rounds (default 3), and each figure is the median over rounds, since this shared machine's
# speed swings by tens of percent from one minute to the next. Runs PyTorch and numpy in the
# peer venv, which benches/peers/setup.sh builds.
#   [ROUNDS=3] bash benches/torch_compare.sh
set -euo pipefail
cd "$(dirname "$0")/.."
# The peer venv (benches/peers/setup.sh builds it on first use, then reuses it).
PY="$(bash benches/peers/setup.sh)/bin/python"
out=$(mktemp -d)
cargo build --release --benches --quiet
for r in $(seq "${ROUNDS:-3}"); do
  cargo bench --bench critic_update >"$out/swarmrl.$r" 2>/dev/null
  "$PY" benches/peers/torch_mlp.py 2 >"$out/torch.$r"
  "$PY" - >"$out/numpy.$r" <<'PY'
import time
import numpy as np
a = np.random.rand(4096, 1024).astype(np.float32)
b = np.random.rand(1024, 1024).astype(np.float32)
a @ b
ts = []
for _ in range(7):
    t = time.perf_counter()
    for _ in range(5):
        a @ b
    ts.append((time.perf_counter() - t) / 5)
print(2 * 4096 * 1024 * 1024 / sorted(ts)[3] / 1e9)
PY
done
python3 - "$out" "${ROUNDS:-3}" <<'PY'
import re, statistics, sys
out, rounds = sys.argv[1], int(sys.argv[2])
LINE = r"(twin )?mlp (\S+) batch=(\d+): (\d+) us/step, ([\d.]+) GFLOP/s"
def parse(path):
    d = {}
    for line in open(path):
        m = re.search(LINE, line)
        if m:
            d[(bool(m.group(1)), m.group(2), m.group(3))] = (int(m.group(4)), float(m.group(5)))
        m = re.search(r"mlp (\S+) batch=(\d+): .*median step (\d+) us, ([\d.]+) GFLOP/s", line)
        if m:
            d[("median", m.group(1), m.group(2))] = (int(m.group(3)), float(m.group(4)))
    return d
sw = [parse(f"{out}/swarmrl.{r}") for r in range(1, rounds + 1)]
to = [parse(f"{out}/torch.{r}") for r in range(1, rounds + 1)]
npy = statistics.median(float(open(f"{out}/numpy.{r}").read()) for r in range(1, rounds + 1))
med = lambda runs, k, i: statistics.median(r[k][i] for r in runs)
print(f"median of {rounds} alternating rounds")
print("| shape (batch) | PyTorch, 2 threads | swarmrl CPU, one update | ratio | swarmrl, twin critics one per core (per update) | ratio |")
print("|---|---|---|---|---|---|")
for k in to[0]:
    s, tw = (False,) + k[1:], (True,) + k[1:]
    if s not in sw[0]:
        continue
    t_us, s_us = med(to, k, 0), med(sw, s, 0)
    twin = (f"{med(sw, tw, 0)/1000:.2f} ms ({med(sw, tw, 1):.0f} GFLOP/s) | {t_us/med(sw, tw, 0):.2f}x"
            if tw in sw[0] else "– | –")
    print(f"| {k[1]} (b{k[2]}) | {t_us/1000:.2f} ms ({med(to, k, 1):.0f} GFLOP/s) | "
          f"{s_us/1000:.2f} ms ({med(sw, s, 1):.0f} GFLOP/s) | {t_us/s_us:.2f}x | {twin} |")
# Each round's own ratio, swarmrl against the PyTorch run beside it: the pairs share the
# machine's state of that minute, which the medians above do not.
print("\nper-round ratios (PyTorch time / swarmrl time), one update | twin critics:")
for k in to[0]:
    s, tw = (False,) + k[1:], (True,) + k[1:]
    if s not in sw[0]:
        continue
    one = [t[k][0] / w[s][0] for t, w in zip(to, sw)]
    line = f"  {k[1]}: " + " ".join(f"{x:.2f}" for x in one) + f" (median {statistics.median(one):.2f})"
    if tw in sw[0]:
        two = [t[k][0] / w[tw][0] for t, w in zip(to, sw)]
        line += " | " + " ".join(f"{x:.2f}" for x in two) + f" (median {statistics.median(two):.2f})"
    print(line)
k = ("median", "64-1024-1024-1024-1", "4096")
if k in sw[0]:
    g = med(sw, k, 1)
    print(f"\nlarge shape, median update step: {med(sw, k, 0)/1000:.1f} ms at {g:.0f} GFLOP/s; "
          f"numpy/OpenBLAS's 4096x1024x1024 product: {npy:.0f} GFLOP/s; swarmrl at {100*g/npy:.0f}% of it")
    nps = [float(open(f"{out}/numpy.{r}").read()) for r in range(1, rounds + 1)]
    per = [100 * w[k][1] / n for w, n in zip(sw, nps)]
    print("  per round, % of numpy: " + " ".join(f"{x:.0f}" for x in per) + f" (median {statistics.median(per):.0f})")
PY
