"""Summarises benches/td3_vs_ddpg.sh's runs: final deterministic returns per seed, TD3's gain
over DDPG, and for the ablation the twin gap and critic-gradient variance averaged over the
second half of training."""
import json
import statistics
import sys
from pathlib import Path

out = Path(sys.argv[1])


def final(run):
    e = json.loads((out / run / "eval.json").read_text())
    return e["mean"], e["std"]


def late_mean(run, key):
    rows = [json.loads(l) for l in (out / run / "metrics.jsonl").read_text().splitlines()]
    vals = [r[key] for r in rows[len(rows) // 2:] if key in r]
    return statistics.fmean(vals) if vals else float("nan")


print("| algo | seed 1 | seed 2 | seed 3 | mean |")
print("|---|---|---|---|---|")
means = {}
for algo in ["ddpg", "td3"]:
    rs = [final(f"{algo}-{s}") for s in (1, 2, 3)]
    means[algo] = statistics.fmean(m for m, _ in rs)
    cells = " | ".join(f"{m:.0f} ± {s:.0f}" for m, s in rs)
    print(f"| {algo} | {cells} | {means[algo]:.0f} |")
gain = (means["td3"] - means["ddpg"]) / abs(means["ddpg"])
print(f"\nTD3 over DDPG: {100 * gain:+.0f}% (Fujimoto et al. 2018 report about +30% at 1M steps)\n")
print("| ablation (seed 1) | final return | twin gap, 2nd half | critic ‖g‖ variance, 2nd half |")
print("|---|---|---|---|")
for name, run in [("no fix", "ablation-none"), ("twin", "ablation-twin"),
                  ("twin + delay", "ablation-twin-delay"), ("all three (TD3)", "td3-1")]:
    m, s = final(run)
    print(f"| {name} | {m:.0f} ± {s:.0f} | {late_mean(run, 'twin_gap'):.3g} | "
          f"{late_mean(run, 'critic_grad_norm_var'):.3g} |")
