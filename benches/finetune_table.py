"""Tables and curves of benches/finetune_pendulum.sh: the evaluation curves of SAC from scratch
and fine-tuned, the zero-shot returns of the nominal and the randomised PPO, and the ablation.

    python3 benches/finetune_table.py runs/finetune-bench [--svg DIR] [--budgets 2000,4000,6000]
        [--main NAME]

Every number is a deterministic evaluation on the shifted env (the same initial states at
every point of a seed's curves: 50 episodes on the pendulum, 20 on the cheetah). NAME is the
fine-tune the others are measured against: `full` (the pendulum's defaults, the default) or
`recipe` (benches/finetune_cheetah.sh's run of configs/cheetah_finetune.toml). Prints Markdown;
writes the charts as SVG (no plotting library needed) into the run directory, or DIR.
"""
import json
import math
import os
import sys

BUDGETS = [2000, 4000, 6000]
N_SEEDS = 0
ABLATIONS = [
    ("full", "all pieces (the defaults)"),
    ("one_rate_utd1", "the actor at the critics' rate (1e-3), 1 update per real step"),
    ("no_sim_data", "no sim data (no prior data, no critic pretraining)"),
    ("no_critic_pretrain", "no critic pretraining on the sim data"),
    ("sim_pretrain_only", "sim data for the critic pretraining only, not in the batches"),
    ("policy_sim_actions", "sim data from the policy alone (no random-action envs)"),
    ("short_critic_warmup", "200 critic-only real updates instead of 800"),
    ("with_bc", "plus the behaviour-cloning anchor (β₀ = 10, decaying over 6000 updates)"),
    ("bc_real", "the anchor (β₀ = 10 over 6000 updates), every batch from the real steps"),
    ("bc_short", "plus the anchor, β₀ = 10 over 2000 updates"),
    ("warmup2000", "2000 critic-only real updates instead of 800"),
    ("alpha0001", "α from 0.001 instead of 0.05"),
    ("alpha0001_warmup2000", "α from 0.001, and 2000 critic-only real updates"),
    ("actor_lr3e4", "the actor's lr 3e-4, the critics' 1e-3"),
    ("actor_lr1e4", "the actor's lr 1e-4, the critics' 1e-3"),
    ("actor_lr5e5", "the actor's lr 5e-5, the critics' 1e-3"),
    ("actor_lr1e4_warmup2000", "the actor's lr 1e-4, and 2000 critic-only real updates"),
    ("actor_lr1e4_sim025", "the actor's lr 1e-4, a quarter of each batch from the sim data"),
    ("actor_lr1e4_utd2", "the actor's lr 1e-4, 2 updates per real step"),
    ("utd2", "2 updates per real step instead of 1"),
    ("actor_lr1e4_utd4", "the actor's lr 1e-4, 4 updates per real step"),
    ("actor_lr3e4_utd2", "the actor's lr 3e-4, 2 updates per real step"),
    ("actor_lr1e4_alpha0001", "the actor's lr 1e-4, α from 0.001"),
    ("bc2", "plus the anchor, β₀ = 2 over 6000 updates"),
    ("alpha0001_warmup2000_actor_lr3e4",
     "α from 0.001, 2000 critic-only real updates, the actor's lr 3e-4"),
    ("layer_norm", "plus LayerNorm in the critics"),
    ("utd4", "4 updates per real step instead of 1"),
    ("utd4_layer_norm", "4 updates per real step, with LayerNorm in the critics"),
    ("utd4_redq5", "4 updates per real step, with 5 critics (REDQ's random pair in the target)"),
    ("anchored", "anchored (β₀ = 10 over 20000 updates) after 10000 critic pretraining updates"),
    ("anchored_strong", "anchored at β₀ = 100, and 5000 critic-only real updates"),
    ("recipe", "the cheetah's recipe (configs/cheetah_finetune.toml)"),
    ("anchor50k_sim", "the anchor over 50000 actor updates, half of each batch from the sim data"),
    ("alpha005", "α from 0.05, the anchor over 50000 actor updates, half sim batches"),
    ("fast_decay", "the anchor over 20000 actor updates, half sim batches"),
    ("fast_decay_utd2", "the anchor over 20000, half sim batches, 2 updates per real step"),
    ("fast_decay_redq5", "the anchor over 20000, half sim batches, 5 critics (REDQ's random pair)"),
    ("redq5", "the anchor over 50000, half sim batches, 5 critics (REDQ's random pair)"),
    ("anchor20k", "the anchor over 20000 actor updates, half of each batch from the sim data"),
    ("no_anchor", "no anchor, half of each batch from the sim data"),
    ("no_anchor_real", "no anchor, every batch from the real steps"),
    ("slow_actor", "no anchor, the actor's lr 3e-5 against the critics' 3e-4, real batches"),
    ("slow_actor_utd4", "no anchor, the actor's lr 3e-5, 4 updates per real step, real batches"),
    ("slow_actor_utd2_w10k",
     "no anchor, the actor's lr 3e-5, 2 updates per real step after 10000 critic-only updates"),
    ("slow_actor_utd2_anchor10k",
     "the actor's lr 3e-5, 2 updates per real step, the anchor over 10000 actor updates"),
    ("slow_actor_utd2", "no anchor, the actor's lr 3e-5, 2 updates per real step, real batches"),
    ("anchor10k", "the anchored recipe with the anchor over 10000 actor updates"),
    ("target_entropy_-0.5", "the anchored recipe with SAC's target entropy at −0.5 per action dimension"),
    ("target_entropy_0", "the anchored recipe with SAC's target entropy at 0 per action dimension"),
    ("slow_actor_utd2_alpha0.2", "no anchor, the actor's lr 3e-5, 2 updates per real step, α from 0.2"),
    ("actor_lr1e-5_utd2", "no anchor, the actor's lr 1e-5, 2 updates per real step"),
    ("slow_actor_utd2_bc10_100k",
     "the actor's lr 3e-5, 2 updates per real step, the anchor β₀ = 10 over 100000 actor updates"),
    ("bc_decay_50000", "the anchored recipe with the anchor over 50000 actor updates"),
    ("fixed_alpha_0.001", "the anchored recipe with α held at 0.001 (no autotuning)"),
    ("fixed_alpha_0.01", "the anchored recipe with α held at 0.01 (no autotuning)"),
    ("target_entropy_0.3", "the anchored recipe with SAC's target entropy at 0.3 per action dimension"),
    ("anchored_recipe", "the anchored recipe: the actor at 3e-4, β₀ = 100 over 20000 actor updates"),
    ("wide_sim", "no anchor, the actor's lr 3e-5, 2 updates per real step, 200000 sim steps, "
                 "noise 0.2, 50000 critic updates on the sim data: the recipe without its "
                 "conservative term"),
    ("wide_sim_cql_5", "wide_sim with the conservative term at 5: the conservative recipe, "
                       "before the calibration"),
    ("slow_actor_utd2_cql_5", "slow_actor_utd2 with the conservative term at 5"),
    ("slow_actor_utd2_noise_0.2", "slow_actor_utd2 with action noise 0.2"),
    ("real_noise_0", "the conservative recipe without noise on the real steps"),
    ("cql_decay_40000", "the conservative recipe with its weight falling to 0 over 40000 actor "
                        "updates"),
]


def calibrated_label(name):
    """benches/finetune_cheetah.sh's calibrated[_decay_X][_cql_X][_actor_lr_X][_utd_X][_warmup_X]
    [_end_X][_after_X][_cw_X][_te_X][_avg_X]."""
    words = {"decay": "the weight falling to 0 over {} actor updates", "cql": "the weight at {}",
             "actor_lr": "the actor's lr {}", "utd": "{} updates per real step",
             "warmup": "the actor's lr rising from 0 over {} actor updates",
             "end": "the weight's decay ending at {}",
             "after": "calibrated after {} actor updates",
             "cw": "{} critic-only updates on the real data",
             "te": "the target entropy {} per action dimension",
             "avg": "the deployed policy the actor's average at τ̄ = {}"}
    parts, rest = [], name[len("calibrated"):]
    while rest:
        key = next(k for k in ("decay", "cql", "actor_lr", "utd", "warmup", "end", "after", "cw", "te", "avg") if rest.startswith(f"_{k}_"))
        rest = rest[len(key) + 2:]
        val = rest.split("_")[0]
        rest = rest[len(val):]
        parts.append(words[key].format(val))
    return "the conservative recipe, calibrated (Cal-QL)" + "".join(", " + p for p in parts)


def add_calibrated(root):
    """The calibrated variants found under `root`'s seeds, as ablation rows."""
    known = {n for n, _ in ABLATIONS}
    names = set()
    for seed in os.listdir(root):
        if os.path.isdir(os.path.join(root, seed)):
            names |= {n for n in os.listdir(os.path.join(root, seed))
                      if n.startswith("calibrated") and not n.endswith(".log")}
    ABLATIONS.extend((n, calibrated_label(n)) for n in sorted(names - known))
MAIN = "full"


def load(path):
    with open(path) as f:
        return json.load(f)


def at(curve, step):
    """The evaluation at `step`, or None where the run was shorter."""
    return next((r["mean"] for r in curve if r["step"] == step), None)


def num(x):
    return "—" if x is None else f"{x:.0f}"


def mean_std(xs):
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / len(xs))


def fmt(xs):
    xs = [x for x in xs if x is not None]
    if not xs:
        return "—"
    m, s = mean_std(xs)
    return f"{m:.0f} ± {s:.0f}"


def worst_drop(curve, zs):
    """How far the curve falls below the zero-shot return, as a share of |zero-shot|."""
    low = min(r["mean"] for r in curve)
    return max(0.0, zs - low) / abs(zs)


def svg_chart(path, title, groups, lines, x_max):
    """groups: (label, colour, [curves]) drawn as mean and a mean ± std band over the curves;
    lines: (label, colour, y) horizontal references."""
    w, h, l, r, t, b = 820, 480, 70, 200, 40, 50
    ys = [y for _, _, cs in groups for c in cs for _, y in c] + [y for _, _, y in lines]
    y0, y1 = min(ys), max(ys)
    pad = (y1 - y0) * 0.05 or 1.0
    y0, y1 = y0 - pad, y1 + pad
    px = lambda x: l + (w - l - r) * x / x_max
    py = lambda y: t + (h - t - b) * (y1 - y) / (y1 - y0)
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<text x="{w / 2 - r / 2}" y="22" text-anchor="middle" font-size="15">{title}</text>',
           f'<rect x="{l}" y="{t}" width="{w - l - r}" height="{h - t - b}" fill="none" stroke="black"/>']
    for i in range(6):
        y = y0 + (y1 - y0) * i / 5
        out.append(f'<text x="{l - 6}" y="{py(y) + 4:.1f}" text-anchor="end">{y:.0f}</text>')
        out.append(f'<line x1="{l}" x2="{w - r}" y1="{py(y):.1f}" y2="{py(y):.1f}" stroke="#ddd"/>')
    for i in range(7):
        x = x_max * i / 6
        out.append(f'<text x="{px(x):.1f}" y="{h - b + 18}" text-anchor="middle">{x:.0f}</text>')
    out.append(f'<text x="{(l + w - r) / 2}" y="{h - 10}" text-anchor="middle">real env steps</text>')
    out.append(f'<text x="16" y="{(t + h - b) / 2}" transform="rotate(-90 16 {(t + h - b) / 2})" text-anchor="middle">deterministic evaluation return</text>')
    legend = []
    for label, colour, curves in groups:
        steps = [s for s, _ in curves[0]]
        stats = [mean_std([dict(c)[s] for c in curves]) for s in steps]
        hi = " ".join(f"{px(s):.1f},{py(m + d):.1f}" for s, (m, d) in zip(steps, stats))
        lo = " ".join(f"{px(s):.1f},{py(m - d):.1f}" for s, (m, d) in reversed(list(zip(steps, stats))))
        out.append(f'<polygon points="{hi} {lo}" fill="{colour}" fill-opacity="0.18" stroke="none"/>')
        line = " ".join(f"{px(s):.1f},{py(m):.1f}" for s, (m, _) in zip(steps, stats))
        out.append(f'<polyline points="{line}" fill="none" stroke="{colour}" stroke-width="2.5"/>')
        legend.append((label + (f" ({len(curves)} seeds)" if len(curves) > 1 else ""), colour, False))
    for label, colour, y in lines:
        out.append(f'<line x1="{l}" x2="{w - r}" y1="{py(y):.1f}" y2="{py(y):.1f}" stroke="{colour}" stroke-dasharray="6 4" stroke-width="1.5"/>')
        legend.append((label, colour, True))
    y = t + 14
    for label, colour, dashed in legend:
        dash = ' stroke-dasharray="6 4"' if dashed else ""
        out.append(f'<line x1="{w - r + 10}" x2="{w - r + 34}" y1="{y}" y2="{y}" stroke="{colour}" stroke-width="2.5"{dash}/>')
        words, rows = label.split(), [""]
        for word in words:
            if len(rows[-1]) + len(word) > 22:
                rows.append("")
            rows[-1] += (" " if rows[-1] else "") + word
        for k, row in enumerate(rows):
            out.append(f'<text x="{w - r + 40}" y="{y + 4 + 14 * k}">{row}</text>')
        y += 14 * len(rows) + 14
    out.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")


def env_name(root):
    for dirpath, _, files in os.walk(root):
        if "comparison.json" in files:
            return load(os.path.join(dirpath, "comparison.json"))["env"]
    return "env"


def main():
    global BUDGETS, MAIN
    if "--main" in sys.argv:
        MAIN = sys.argv[sys.argv.index("--main") + 1]
    if "--budgets" in sys.argv:
        BUDGETS = [int(b) for b in sys.argv[sys.argv.index("--budgets") + 1].split(",")]
    root = sys.argv[1] if len(sys.argv) > 1 else "runs/finetune-bench"
    svg_dir = sys.argv[sys.argv.index("--svg") + 1] if "--svg" in sys.argv else root
    seeds = sorted((d for d in os.listdir(root) if d.startswith("seed")), key=lambda d: int(d[4:]))
    add_calibrated(root)
    rows = {}
    for s in seeds:
        d = os.path.join(root, s)
        if not os.path.exists(os.path.join(d, MAIN, "comparison.json")):
            continue
        full = load(os.path.join(d, MAIN, "comparison.json"))
        # SAC from scratch is the same run whichever fine-tune ran beside it: the first that
        # has it.
        scratch = full["scratch_curve"]
        for name, _ in ABLATIONS:
            path = os.path.join(d, name, "comparison.json")
            if not scratch and os.path.exists(path):
                scratch = load(path)["scratch_curve"]
        # --scratch-from DIR: the same seed's SAC from scratch of an earlier benchmark run.
        if not scratch and "--scratch-from" in sys.argv:
            other = sys.argv[sys.argv.index("--scratch-from") + 1]
            for name in [MAIN] + [n for n, _ in ABLATIONS]:
                path = os.path.join(other, s, name, "comparison.json")
                if not scratch and os.path.exists(path):
                    scratch = load(path)["scratch_curve"]
            if not scratch:
                sys.exit(f"{other}/{s}: no SAC from scratch")
        rows[s] = {
            "nominal": load(os.path.join(d, "zero_shot_nominal.json"))["mean"],
            "randomized": full["ppo_zero_shot"]["mean"],
            "scratch": scratch,
            "variants": {name: load(os.path.join(d, name, "comparison.json"))["finetuned_curve"]
                         for name, _ in ABLATIONS
                         if os.path.exists(os.path.join(d, name, "comparison.json"))},
        }
    if not rows:
        sys.exit(f"{root}: no finished seeds")
    global N_SEEDS
    N_SEEDS = len(rows)
    print(f"{len(rows)} seeds, deterministic evaluations on the shifted env.\n")
    print("| seed | zero-shot, nominal PPO | zero-shot, randomised PPO | "
          + " | ".join(f"scratch @{b} | fine-tuned @{b}" for b in BUDGETS) + " | worst drop below zero-shot |")
    print("|---" * (4 + 2 * len(BUDGETS)) + "|")
    for s, r in rows.items():
        ft = r["variants"][MAIN]
        cells = [f"{num(at(r['scratch'], b))} | {num(at(ft, b))}" for b in BUDGETS]
        print(f"| {s[4:]} | {r['nominal']:.0f} | {r['randomized']:.0f} | " + " | ".join(cells)
              + f" | {100 * worst_drop(ft, r['randomized']):.1f}% |")
    print()
    print("| policy | " + " | ".join(f"@{b}" for b in BUDGETS) + " |")
    print("|---" * (1 + len(BUDGETS)) + "|")
    rs = list(rows.values())
    print("| zero-shot, nominal PPO | " + " | ".join(fmt([r["nominal"] for r in rs]) for _ in BUDGETS) + " |")
    print("| zero-shot, randomised PPO | " + " | ".join(fmt([r["randomized"] for r in rs]) for _ in BUDGETS) + " |")
    print("| SAC from scratch | " + " | ".join(fmt([at(r["scratch"], b) for r in rs]) for b in BUDGETS) + " |")
    print("| SAC fine-tuned | " + " | ".join(fmt([at(r["variants"][MAIN], b) for r in rs]) for b in BUDGETS) + " |")
    print()
    print("Fine-tuned minus scratch, per seed:")
    for b in BUDGETS:
        pairs = [(at(r["variants"][MAIN], b), at(r["scratch"], b)) for r in rs]
        diffs = [f - c for f, c in pairs if f is not None and c is not None]
        if not diffs:
            continue
        m, sd = mean_std(diffs)
        wins = sum(d >= 0 for d in diffs)
        print(f"- @{b}: {', '.join(f'{d:+.0f}' for d in diffs)}; mean {m:+.0f} ± {sd:.0f}; ahead on {wins} of {len(diffs)}")
    print("\nFine-tuned minus zero-shot (randomised), per seed:")
    for b in BUDGETS:
        diffs = [at(r["variants"][MAIN], b) - r["randomized"] for r in rs
                 if at(r["variants"][MAIN], b) is not None]
        if not diffs:
            continue
        m, sd = mean_std(diffs)
        print(f"- @{b}: {', '.join(f'{d:+.0f}' for d in diffs)}; mean {m:+.0f} ± {sd:.0f}")
    print("\nAblation (SAC fine-tuned, mean ± std over seeds; worst drop = the largest fall of a "
          "seed's curve below its zero-shot return, as a share of it, worst seed):\n")
    print("| fine-tune | " + " | ".join(f"@{b}" for b in BUDGETS)
          + f" | {MAIN} on the same seeds, at the row's last budget | worst drop |")
    print("|---" * (3 + len(BUDGETS)) + "|")
    for name, label in ABLATIONS:
        have = [s for s, r in rows.items() if name in r["variants"]]
        if not have:
            continue
        cells = [fmt([at(rows[s]["variants"][name], b) for s in have]) for b in BUDGETS]
        reached = [b for b in BUDGETS if all(at(rows[s]["variants"][name], b) is not None for s in have)]
        last = reached[-1] if reached else BUDGETS[-1]
        same = fmt([at(rows[s]["variants"][MAIN], last) for s in have]) + f" @{last}"
        drop = max(worst_drop(rows[s]["variants"][name], rows[s]["randomized"]) for s in have)
        seeds = "" if len(have) == len(rows) else f" (seeds {', '.join(s[4:] for s in have)})"
        print(f"| {label}{seeds} | " + " | ".join(cells) + f" | {same} | {100 * drop:.0f}% |")
    x_max = min(max(p["step"] for p in r["scratch"]) for r in rs)
    clip = lambda c: [(p["step"], p["mean"]) for p in c if p["step"] <= x_max]
    zs_n, zs_r = mean_std([r["nominal"] for r in rs])[0], mean_std([r["randomized"] for r in rs])[0]
    svg_chart(os.path.join(svg_dir, "finetune_curves.svg"),
              f"Shifted {env_name(root)}: deterministic evaluation (mean ± std over seeds)",
              [("SAC from scratch", "#d62728", [clip(r["scratch"]) for r in rs]),
               ("SAC fine-tuned from the randomised PPO", "#1f77b4",
                [clip(r["variants"][MAIN]) for r in rs])],
              [("zero-shot, randomised PPO", "#2ca02c", zs_r), ("zero-shot, nominal PPO", "#7f7f7f", zs_n)],
              x_max)
    colours = ["#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
               "#7f7f7f", "#d62728", "#2ca02c"]
    steps = [s for s, _ in clip(rs[0]["scratch"])]
    groups = []
    for i, (name, label) in enumerate(ABLATIONS):
        if all(name in r["variants"] for r in rs):
            # The steps every seed's run reached: a shorter variant stops where it ends.
            reach = [s for s in steps if all(at(r["variants"][name], s) is not None for r in rs)]
            mean = [(s, mean_std([at(r["variants"][name], s) for r in rs])[0]) for s in reach]
            groups.append((label, colours[i % len(colours)], [mean]))
    svg_chart(os.path.join(svg_dir, "finetune_ablation.svg"), "Fine-tune ablation: mean over seeds",
              groups, [("zero-shot, randomised PPO", "#2ca02c", zs_r)], x_max)
    print(f"\nCharts: {svg_dir}/finetune_curves.svg, {svg_dir}/finetune_ablation.svg")


if __name__ == "__main__":
    main()
