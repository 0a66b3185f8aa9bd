#!/usr/bin/env bash
# One critic update (forward, backward, Adam) at the shapes of shared/peers/torch_mlp.py:
# PyTorch on 2 threads beside swarmrl's CPU backend, one after the other on the same machine,
# and the ratio. Needs the peer venv (shared/peers/setup.sh prints its path).
#   bash benches/torch_compare.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PEER_VENV:-/tmp/peer-venv}/bin/python
[ -x "$PY" ] || PY="$(bash ../shared/peers/setup.sh)/bin/python"
cargo bench --bench critic_update >/tmp/swarmrl_critic.txt 2>/dev/null
"$PY" ../shared/peers/torch_mlp.py 2 >/tmp/torch_critic.txt
python3 - <<'PY'
import re
def parse(path, key):
    out = {}
    for line in open(path):
        if "twin" in line: continue
        m = re.search(r"mlp (\S+) batch=(\d+): (\d+) us/step, ([\d.]+) GFLOP/s", line)
        if m: out[(m.group(1), m.group(2))] = (int(m.group(3)), float(m.group(4)))
    return out
s, t = parse("/tmp/swarmrl_critic.txt", "swarmrl"), parse("/tmp/torch_critic.txt", "torch")
tw = {}
for line in open("/tmp/swarmrl_critic.txt"):
    m = re.search(r"twin mlp (\S+) batch=(\d+): (\d+) us/step, ([\d.]+) GFLOP/s", line)
    if m: tw[(m.group(1), m.group(2))] = (int(m.group(3)), float(m.group(4)))
print("| shape (batch) | PyTorch, 2 threads | swarmrl CPU, one update | ratio | swarmrl, twin critics one per core (per update) | ratio |")
print("|---|---|---|---|---|---|")
for k in t:
    if k in s:
        twin = f"{tw[k][0]/1000:.2f} ms ({tw[k][1]:.0f} GFLOP/s) | {t[k][0]/tw[k][0]:.2f}x" if k in tw else "– | –"
        print(f"| {k[0]} (b{k[1]}) | {t[k][0]/1000:.2f} ms ({t[k][1]:.0f} GFLOP/s) | {s[k][0]/1000:.2f} ms ({s[k][1]:.0f} GFLOP/s) | {t[k][0]/s[k][0]:.2f}x | {twin} |")
PY
