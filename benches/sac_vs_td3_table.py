"""Summarises benches/sac_vs_td3_ant.sh's runs: final deterministic returns, and the env steps
at which each algorithm's training return (averaged over a window of log lines) first reaches
90% of TD3's final training return. (Reaching all of it is a coin toss on a plateau: TD3 itself
would "reach" it only at its last line.)"""
import json
import statistics
import sys
from pathlib import Path

out = Path(sys.argv[1])
seeds = sys.argv[2:] or ["1"]
WINDOW = 5
FRACTION = 0.9


def curve(run):
    rows = [json.loads(l) for l in (out / run / "metrics.jsonl").read_text().splitlines()]
    rows = [r for r in rows if "episode_return" in r]
    steps = [r["step"] for r in rows]
    rets = [r["episode_return"] for r in rows]
    smooth = [statistics.fmean(rets[max(0, i - WINDOW + 1):i + 1]) for i in range(len(rets))]
    return steps, smooth


def first_reach(run, level):
    steps, smooth = curve(run)
    return next((s for s, v in zip(steps, smooth) if v >= level), None)


print("| seed | SAC final (deterministic) | TD3 final (deterministic) | TD3 final training return "
      f"| steps SAC needs to reach {FRACTION:.0%} of it | steps TD3 needs |")
print("|---|---|---|---|---|---|")
for seed in seeds:
    ev = {a: json.loads((out / f"{a}-{seed}" / "eval.json").read_text()) for a in ("sac", "td3")}
    level = curve(f"td3-{seed}")[1][-1]
    target = level - (1 - FRACTION) * abs(level)
    reach = {a: first_reach(f"{a}-{seed}", target) for a in ("sac", "td3")}
    fmt = lambda s: "not reached" if s is None else f"{s:,}"
    print(f"| {seed} | {ev['sac']['mean']:.0f} ± {ev['sac']['std']:.0f} | "
          f"{ev['td3']['mean']:.0f} ± {ev['td3']['std']:.0f} | {level:.0f} | "
          f"{fmt(reach['sac'])} | {fmt(reach['td3'])} |")
print(f"\n(training returns averaged over the last {WINDOW} log lines)")
