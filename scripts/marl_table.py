#!/usr/bin/env python3
"""Builds the results table of docs/results.md from the JSON files that
scripts/marl_experiments.sh writes (one per checkpoint and evaluation mode).

    scripts/marl_table.py [OUTDIR]     (default: out/marl; out/paper for the
                                        paper plant's run)
    scripts/marl_table.py OUTDIR --mappo   (scripts/mappo_paper.sh's run: the
                                            paper's rows on the MAPPO recipe)
"""
import json
import os
import sys

args = [a for a in sys.argv[1:] if not a.startswith("--")]
out = args[0] if args else "out/marl"
# --paper: add the paper's median of the same row (its Table "Numerical
# statistics of box-plots"), for the paper plant's run.
mappo = "--mappo" in sys.argv
with_paper = "--paper" in sys.argv or mappo

PAPER = {
    "Random": 4349, "Low": 4150, "Medium": 4180, "High": 4552,
    ("marl_scratch", "na"): 4338, ("marl_scratch", "assisted"): 4338,
    ("marl_low", "assisted"): 4220, ("marl_low", "na"): 4459,
    ("marl_medium", "assisted"): 4221, ("marl_medium", "na"): 4311,
    ("marl_high", "assisted"): 4617, ("marl_high", "na"): 4642,
    ("hybrid_high_joint", "assisted"): 4581, ("hybrid_high_joint", "na"): 4614,
    ("hybrid_high_separate", "assisted"): 4641, ("hybrid_high_separate", "na"): 4650,
    ("hybrid_star_separate", "assisted"): 4645, ("hybrid_star_separate", "na"): 4712,
}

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
    ("High + MARL junctions only, lr 3e-4, grad-norm 0.5, 600 episodes (ours)", "junctions_stable", "high"),
    ("High + MARL junctions, MARL* (ours)", "junctions_star", "high"),
    ("High + MARL junctions, shared actor (ours)", "junctions_high_share", "high"),
    ("MARL + High, shared actors", "marl_high_share", "high"),
    ("Hybrid MARL + High, separate critic, shared actors", "hybrid_high_separate_share", "high"),
    ("MARL, large batches, time-discounted returns, 1200 episodes (ours)", "scratch_big_time", "random"),
    ("MARL, large batches, paper's returns, 1200 episodes (ours)", "scratch_big_decision", "random"),
    ("MARL, per-storage actors, large batches, 2400 episodes (ours)", "scratch_per_storage", "random"),
    ("MARL + High, per-storage actors, large batches, 1200 episodes (ours)", "high_per_storage", "high"),
    ("MARL + High, per-storage actors, imitation 1.0, 600 episodes (ours)", "high_per_storage_imitation", "high"),
    # The paper plant's recipe rows (LAYOUT=layouts/paper.ron).
    ("MARL + High, per-storage shared actor, imitation 1.0, 600 episodes (ours)", "ps_high_imitation", "high"),
    ("  then PPO alone from it, 600 episodes (ours)", "ps_finetune_na", "high"),
    ("MARL, per-storage shared actor, from scratch, 1200 episodes (ours)", "ps_scratch", "high"),
    ("Hybrid, per-storage shared actor + junction actors, High + imitation, 600 episodes (ours)", "ps_hybrid_imitation", "high"),
]
# scripts/mappo_paper.sh's rows: the paper's configurations on the MAPPO
# recipe (the paper's medians by the same row of its table).
MAPPO_ROWS = [
    ("MARL (from scratch)", "mappo_scratch", "random", "marl_scratch"),
    ("MARL + Low", "mappo_low", "low", "marl_low"),
    ("MARL + Medium", "mappo_medium", "medium", "marl_medium"),
    ("MARL + High", "mappo_high", "high", "marl_high"),
    ("Hybrid MARL + High, joint critic", "mappo_hybrid_joint", "high", "hybrid_high_joint"),
    ("Hybrid MARL + High, separate critic", "mappo_hybrid_separate", "high", "hybrid_high_separate"),
    ("Hybrid MARL + MARL*, separate critic", "mappo_hybrid_star", "high", "hybrid_star_separate"),
    ("Hybrid MARL + High, joint critic, run seed 1", "mappo_hybrid_joint_s1", "high", None),
    ("Hybrid MARL + High, separate critic, run seed 1", "mappo_hybrid_separate_s1", "high", None),
]
if mappo:
    ROWS = [(label, name, base) for label, name, base, _ in MAPPO_ROWS]
    for _, name, _, paper_name in MAPPO_ROWS:
        for mode in ("na", "assisted"):
            if (paper_name, mode) in PAPER:
                PAPER[(name, mode)] = PAPER[(paper_name, mode)]
MODES = [("assisted", "Assisted"), ("na", "NA"), ("na-sampled", "NA, sampled")]


def fmt(x):
    return f"{x:.0f}" if abs(x - round(x)) < 1e-9 else f"{x:.1f}"


def row(label, s, paper_key=None):
    t = s["throughput"]
    cells = [label] + [fmt(t[k]) for k in ("min", "q1", "median", "q3", "max")]
    if with_paper:
        cells.append(str(PAPER.get(paper_key, "")))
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


head = ["Experiment", "Min", "Q1", "Median", "Q3", "Max"]
if with_paper:
    head.append("paper's median")
head += ["median % vs assistant", "paired % vs assistant (95% CI)", "W/L"]
print("| " + " | ".join(head) + " |")
print("|" + "---|" * len(head))
h = json.load(open(os.path.join(out, "heuristics.json")))
for s in h["summaries"]:
    label = s["label"].capitalize()
    print(row(label, {**s, "vs_baseline": None}, label))
for label, name, base in ROWS:
    for mode, mlabel in MODES:
        p = os.path.join(out, f"{name}.{mode}.json")
        if not os.path.exists(p):
            continue
        d = json.load(open(p))
        s = [x for x in d["summaries"] if x["label"] != base]
        if s:
            print(row(f"{label} ({mlabel})", s[0], (name, mode)))

# The transfer study (paper plant run only): the per-storage checkpoint on
# other plants, zero-shot and fine-tuned, against their own tuned High.
transfer = []
for plant in ("three_loop", "ring4"):
    modes = [("transfer_{}.zero", "zero-shot"), ("transfer_{}.tuned", "after a 160-episode fine-tune")]
    if plant == "ring4":
        modes += [("transfer_{}.long", "after a 1600-episode fine-tune"),
                  ("{}_scratch", "the same 1600 episodes from scratch (no transfer)")]
    for stem, mlabel in modes:
        p = os.path.join(out, stem.format(plant) + ".json")
        if os.path.exists(p):
            d = json.load(open(p))
            hs = [x for x in d["summaries"] if x["label"] == "high"]
            s = [x for x in d["summaries"] if x["label"] != "high"]
            if s and hs:
                transfer.append((plant, mlabel, hs[0], s[0]))
if transfer:
    print()
    print("| Plant | checkpoint | High median | its median | median % vs High | paired % vs High (95% CI) | W/L |")
    print("|---|---|---|---|---|---|---|")
    for plant, mlabel, h, s in transfer:
        v = s["vs_baseline"]
        p = v["pct"]
        print(f"| {plant} | {mlabel} | {fmt(h['throughput']['median'])} | {fmt(s['throughput']['median'])} | "
              f"{v['median_pct']:+.2f} | {p['mean']:+.2f} [{p['lo']:+.2f}, {p['hi']:+.2f}] | {v['wins']}/{v['losses']} |")
