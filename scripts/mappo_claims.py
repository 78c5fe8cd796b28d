#!/usr/bin/env python3
"""The paper's claims, tested on scripts/mappo_paper.sh's run: each one
paired by seed on the 150 held-out seeds (the per-episode CSVs the script
writes beside each evaluation), with its mean paired %, Student-t 95 %
interval, wins/losses, and whether it holds.

    scripts/mappo_claims.py OUTDIR     (default: out/mappo_paper)

"At least" holds unless the interval lies wholly below the bar; "above"
holds only if it lies wholly above; "within 2 %" holds if the interval lies
inside +-2 %.
"""
import csv
import math
import os
import sys
from collections import defaultdict

out = sys.argv[1] if len(sys.argv) > 1 else "out/mappo_paper"

# Student-t 0.975 quantiles by degrees of freedom (149 for 150 seeds).
T975 = {149: 1.9760, 39: 2.0227, 19: 2.0930, 9: 2.2622}


def episodes(name, mode):
    """Per policy (in file order), seed -> throughput."""
    by = defaultdict(dict)
    order = []
    with open(os.path.join(out, f"{name}.{mode}.csv")) as f:
        for r in csv.DictReader(f):
            if r["policy"] not in by:
                order.append(r["policy"])
            by[r["policy"]][int(r["seed"])] = float(r["throughput"])
    return [by[p] for p in order]


def ckpt(name, mode):
    return episodes(name, mode)[1]


def base(name, mode):
    return episodes(name, mode)[0]


def paired(a, b):
    """a against b, paired by seed: (mean %, lo, hi, wins, losses)."""
    seeds = sorted(set(a) & set(b))
    d = [100.0 * (a[s] - b[s]) / b[s] for s in seeds]
    n = len(d)
    m = sum(d) / n
    sd = math.sqrt(sum((x - m) ** 2 for x in d) / (n - 1)) if n > 1 else 0.0
    h = T975.get(n - 1, 1.96) * sd / math.sqrt(n)
    w = sum(a[s] > b[s] for s in seeds)
    lo = sum(a[s] < b[s] for s in seeds)
    return m, m - h, m + h, w, lo


def verdict(kind, bar, lo, hi):
    if kind == "within":
        return "holds" if -bar <= lo and hi <= bar else "does not hold"
    if kind == "above":
        return "holds" if lo > bar else "does not hold"
    return "holds" if hi >= bar else "does not hold"  # at least


CLAIMS = [
    ("vanilla MARL within 2 % of Random", "within", 2.0,
     lambda: (ckpt("mappo_scratch", "na"), base("mappo_scratch", "na"))),
    ("MARL + L (NA) at least +5 % over Low", "least", 5.0,
     lambda: (ckpt("mappo_low", "na"), base("mappo_low", "na"))),
    ("MARL + M (NA) above Medium", "above", 0.0,
     lambda: (ckpt("mappo_medium", "na"), base("mappo_medium", "na"))),
    ("MARL + H (NA) above High", "above", 0.0,
     lambda: (ckpt("mappo_high", "na"), base("mappo_high", "na"))),
]
for label, name in [("MARL + L", "mappo_low"), ("MARL + M", "mappo_medium"),
                    ("MARL + H", "mappo_high"), ("Hybrid + H, joint", "mappo_hybrid_joint"),
                    ("Hybrid + H, separate", "mappo_hybrid_separate"),
                    ("Hybrid + MARL*, separate", "mappo_hybrid_star")]:
    CLAIMS.append((f"{label}: NA at least assisted", "least", 0.0,
                   lambda n=name: (ckpt(n, "na"), ckpt(n, "assisted"))))
CLAIMS += [
    ("separate critics at least joint (hybrid + H, NA)", "least", 0.0,
     lambda: (ckpt("mappo_hybrid_separate", "na"), ckpt("mappo_hybrid_joint", "na"))),
    ("  the same, run seed 1", "least", 0.0,
     lambda: (ckpt("mappo_hybrid_separate_s1", "na"), ckpt("mappo_hybrid_joint_s1", "na"))),
    ("MARL* at least MARL (hybrid, separate, NA)", "least", 0.0,
     lambda: (ckpt("mappo_hybrid_star", "na"), ckpt("mappo_hybrid_separate", "na"))),
]

print("| claim | paired % (95% CI) | W/L | verdict |")
print("|---|---|---|---|")
for label, kind, bar, pair in CLAIMS:
    try:
        a, b = pair()
    except (FileNotFoundError, IndexError):
        print(f"| {label} | (not run) | | |")
        continue
    m, lo, hi, w, l = paired(a, b)
    print(f"| {label} | {m:+.2f} [{lo:+.2f}, {hi:+.2f}] | {w}/{l} | {verdict(kind, bar, lo, hi)} |")
