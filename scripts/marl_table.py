#!/usr/bin/env python3
"""Builds the results table of docs/results.md from the JSON files that
scripts/marl_experiments.sh writes (one per checkpoint and evaluation mode).

    scripts/marl_table.py [OUTDIR]     (default: out/marl)
"""
import json
import os
import sys

out = sys.argv[1] if len(sys.argv) > 1 else "out/marl"

ROWS = [
    ("MARL (from scratch)", "marl_scratch", "random"),
    ("MARL + Low", "marl_low", "low"),
    ("MARL + Medium", "marl_medium", "medium"),
    ("MARL + High", "marl_high", "high"),
    ("Hybrid MARL + High, joint critic", "hybrid_high_joint", "high"),
    ("Hybrid MARL + High, separate critic", "hybrid_high_separate", "high"),
    ("Hybrid MARL + MARL*, separate critic", "hybrid_star_separate", "high"),
    ("MARL + High, time-discounted returns (ours)", "marl_high_time", "high"),
    ("MARL, time-discounted returns (ours)", "marl_scratch_time", "random"),
    ("High + MARL junctions only (ours)", "junctions_high", "high"),
    ("High + MARL junctions, MARL* (ours)", "junctions_star", "high"),
    ("High + MARL junctions, shared actor (ours)", "junctions_high_share", "high"),
    ("MARL + High, shared actors", "marl_high_share", "high"),
    ("Hybrid MARL + High, separate critic, shared actors", "hybrid_high_separate_share", "high"),
    ("MARL, large batches, time-discounted returns, 1200 episodes (ours)", "scratch_big_time", "random"),
    ("MARL, large batches, paper's returns, 1200 episodes (ours)", "scratch_big_decision", "random"),
    ("MARL, per-storage actors, large batches, 2400 episodes (ours)", "scratch_per_storage", "random"),
    ("MARL + High, per-storage actors, large batches, 1200 episodes (ours)", "high_per_storage", "high"),
    ("MARL + High, per-storage actors, imitation 1.0, 600 episodes (ours)", "high_per_storage_imitation", "high"),
]
MODES = [("assisted", "Assisted"), ("na", "NA"), ("na-sampled", "NA, sampled")]


def fmt(x):
    return f"{x:.0f}" if abs(x - round(x)) < 1e-9 else f"{x:.1f}"


def row(label, s):
    t = s["throughput"]
    cells = [label] + [fmt(t[k]) for k in ("min", "q1", "median", "q3", "max")]
    v = s.get("vs_baseline")
    if v:
        p = v["pct"]
        cells += [
            f"{v['median_pct']:+.2f}",
            f"{p['mean']:+.2f} [{p['lo']:+.2f}, {p['hi']:+.2f}]",
            f"{v['wins']}/{v['losses']}",
        ]
    else:
        cells += ["", "", ""]
    return "| " + " | ".join(cells) + " |"


print("| Experiment | Min | Q1 | Median | Q3 | Max | median % vs assistant | paired % vs assistant (95% CI) | W/L |")
print("|---|---|---|---|---|---|---|---|---|")
h = json.load(open(os.path.join(out, "heuristics.json")))
for s in h["summaries"]:
    print(row(s["label"].capitalize(), {**s, "vs_baseline": None}))
for label, name, base in ROWS:
    for mode, mlabel in MODES:
        p = os.path.join(out, f"{name}.{mode}.json")
        if not os.path.exists(p):
            continue
        d = json.load(open(p))
        s = [x for x in d["summaries"] if x["label"] != base]
        if s:
            print(row(f"{label} ({mlabel})", s[0]))
