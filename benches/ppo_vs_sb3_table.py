"""The table of benches/ppo_vs_sb3_pendulum.sh from its results.jsonl: per system and gSDE
setting, the mean ± std over seeds of the Gymnasium return at each budget (with the number of
seeds behind it, where a run stopped early), and the training throughput at the largest
budget; then swarmrl's throughput over SB3's.
   python benches/ppo_vs_sb3_table.py RESULTS.jsonl"""
import json
import statistics
import sys

rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
budgets = sorted({r["budget"] for r in rows})
top = budgets[-1]
keys = sorted({(r["system"], r["sde"]) for r in rows}, reverse=True)
print("| system | gSDE | seeds | " + " | ".join(f"{b // 1000}k steps" for b in budgets)
      + " | env-steps/s |")
print("|---|---|---|" + "---|" * len(budgets) + "---|")
sps = {}
for k in keys:
    rs = [r for r in rows if (r["system"], r["sde"]) == k]
    cells = []
    for b in budgets:
        v = [r["mean"] for r in rs if r["budget"] == b]
        n = len({r["seed"] for r in rs})
        cell = f"{statistics.mean(v):.0f} ± {statistics.pstdev(v):.0f}" if v else "—"
        cells.append(cell + (f" (n = {len(v)})" if v and len(v) < n else ""))
    t = [r["steps"] / r["train_s"] for r in rs if r["budget"] == top and "train_s" in r]
    sps[k] = statistics.mean(t) if t else float("nan")
    seeds = len({r["seed"] for r in rs})
    print(f"| {k[0]} | {'yes' if k[1] else 'no'} | {seeds} | " + " | ".join(cells)
          + f" | {sps[k]:.0f} |")
for k in keys:
    for j in keys:
        if k[0] == "swarmrl" and j[0] == "sb3":
            print(f"throughput: swarmrl (gSDE {'on' if k[1] else 'off'}) is {sps[k] / sps[j]:.1f}x "
                  f"SB3 (gSDE {'on' if j[1] else 'off'})")
