#!/usr/bin/env python3
"""Trains the shipped generalist (`policies/general.safetensors`) and
regenerates the table of docs/results.md, "One dispatcher for any plant".

1. Writes the training family and the held-out plants with
   scripts/plant_family.py: training = generator seed 23 (the seed the
   shipped family plants came from) indices 0 1 3 5 7 8 (rings) and 10 12
   13 (chains), plus the shipped family_ring3a, family_ring5a,
   family_chain5a and ring4; held out = generator seed 4242, which nothing
   else in the repository uses, indices 0-3 (rings) and 4-5 (chains).
   holdout_chain4a and holdout_ring4a (seed 23, indices 4 and 9) stay out
   of training too, as do three_loop and paper.
2. Tunes High and Medium on every generated plant (`mhs-des tune`).
3. `mhs-des train --family OUT/train --out OUT/general.safetensors`.
4. The per-plant search (`mhs-des train`, no flags) on each generated
   held-out plant (the shipped plants' per-plant numbers are the shipped
   checkpoints'), and the fine-tune from the generalist (`--init general`,
   whose default is a fine-tune's budget); wall times in OUT/times.json.
5. On 150 held-out seeds 0..149, per plant: tuned High, tuned Medium, the
   generalist zero-shot and the per-plant search, each paired against the
   plant's best tuned heuristic (the better mean of the two); prints the
   markdown table.

    scripts/generalist.py [OUT]      (default out/general; run from the repository root)

A step whose output exists is not run again. About 60 minutes on 2 cores.
"""
import csv
import json
import math
import os
import statistics
import subprocess
import sys
import time

BIN = "./target/release/mhs-des"
OUT = sys.argv[1] if len(sys.argv) > 1 else "out/general"
TRAIN = [(23, i, None) for i in (0, 1, 3, 5, 7, 8)] + [(23, i, "chain") for i in (10, 12, 13)]
SHIPPED_TRAIN = ["family_ring3a", "family_ring5a", "family_chain5a", "ring4"]
HELDOUT = [(4242, i, None) for i in range(4)] + [(4242, i, "chain") for i in (4, 5)]
SHIPPED_HELDOUT = ["holdout_chain4a", "holdout_ring4a", "three_loop", "paper"]
SEEDS = 150


def sh(*args, timed=None):
    """Runs a command; with `timed`, records its wall time under that key
    in OUT/times.json."""
    print("+", " ".join(args), file=sys.stderr, flush=True)
    t0 = time.monotonic()
    subprocess.run(args, check=True)
    if timed:
        path = os.path.join(OUT, "times.json")
        times = json.load(open(path)) if os.path.exists(path) else {}
        times[timed] = round(time.monotonic() - t0, 1)
        with open(path, "w") as f:
            json.dump(times, f, indent=1, sort_keys=True)


def generate(folder, plants):
    os.makedirs(folder, exist_ok=True)
    files = []
    for seed, index, topology in plants:
        f = os.path.join(folder, f"fam_s{seed}_{index}.ron")
        if not os.path.exists(f):
            extra = ["--topology", topology] if topology else []
            sh("python3", "scripts/plant_family.py", "--seed", str(seed), "--index", str(index), "--out", folder, *extra)
        if not os.path.exists(os.path.join(folder, "policies", f"fam_s{seed}_{index}", "high.ron")):
            sh(BIN, "tune", "--layout", f, "--quiet")
        files.append(f)
    return files


def t95(n):
    # Student t 0.975 quantile (n - 1 degrees of freedom); n >= 30 here.
    return 1.96 + 2.4 / max(n - 1, 1)


def paired(xs, base):
    pct = [100.0 * (x / b - 1.0) for x, b in zip(xs, base)]
    m = statistics.fmean(pct)
    h = t95(len(pct)) * statistics.stdev(pct) / math.sqrt(len(pct))
    wins = sum(x > b for x, b in zip(xs, base))
    losses = sum(x < b for x, b in zip(xs, base))
    return m, m - h, m + h, wins, losses


def evaluate(layout, policies, name):
    path = os.path.join(OUT, "eval", f"{name}.csv")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    if not os.path.exists(path):
        sh(BIN, "eval", "--layout", layout, "--policies", ",".join(policies), "--seeds", str(SEEDS), "--csv", path, "--quiet")
    rows = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            rows.setdefault(r["policy"], []).append(float(r["throughput"]))
    return [rows[p] for p in rows]


def main():
    train = generate(os.path.join(OUT, "train"), TRAIN)
    for n in SHIPPED_TRAIN:
        dst = os.path.join(OUT, "train", f"{n}.ron")
        if not os.path.exists(dst):
            with open(f"layouts/{n}.ron") as src, open(dst, "w") as d:
                d.write(src.read())
    held = generate(os.path.join(OUT, "heldout"), HELDOUT)
    general = os.path.join(OUT, "general.safetensors")
    if not os.path.exists(general):
        sh(BIN, "train", "--family", os.path.join(OUT, "train"), "--out", general, timed="general")
    plants = [(f, os.path.join(OUT, "search", os.path.basename(f).replace(".ron", ".safetensors")), "held-out (generated)") for f in held]
    for f, ck, _ in plants:
        name = os.path.basename(f).replace(".ron", "")
        if not os.path.exists(ck):
            sh(BIN, "train", "--layout", f, "--out", ck, "--quiet", timed=f"search {name}")
        # The fine-tune from the generalist, at --init's own budget.
        ft = ck.replace(os.sep + "search" + os.sep, os.sep + "finetune" + os.sep)
        os.makedirs(os.path.dirname(ft), exist_ok=True)
        if not os.path.exists(ft):
            sh(BIN, "train", "--layout", f, "--out", ft, "--init", "general", "--quiet", timed=f"finetune {name}")
    plants += [(f"layouts/{n}.ron", "marl", "held-out (shipped)") for n in SHIPPED_HELDOUT]
    plants += [(f"layouts/{n}.ron", "marl", "training (shipped)") for n in SHIPPED_TRAIN]
    print("| plant | role | tuned High | tuned Medium | generalist vs best tuned | median ratio | per-plant search vs best tuned | share of the search's gain | fine-tune (`--init general`) vs best tuned |")
    print("|---|---|---|---|---|---|---|---|---|")
    shares = []
    for f, ck, role in plants:
        name = os.path.basename(f).replace(".ron", "")
        ft = ck.replace(os.sep + "search" + os.sep, os.sep + "finetune" + os.sep)
        extra = [ft] if os.path.exists(ft) else []
        rows = evaluate(f, ["high", "medium", general, ck] + extra, name)
        high, medium, gen, search = rows[:4]
        best, word = (high, "high") if statistics.fmean(high) >= statistics.fmean(medium) else (medium, "medium")
        g = paired(gen, best)
        s = paired(search, best)
        ratio = statistics.median(gen) / statistics.median(best)
        share = g[0] / s[0] if s[0] > 0 else float("nan")
        if role.startswith("held-out") and s[0] > 0:
            shares.append(share)
        fmt = lambda p: f"{p[0]:+.2f} % [{p[1]:+.2f}, {p[2]:+.2f}] {p[3]}/{p[4]}"
        print(
            f"| {name} | {role} | {statistics.median(high):g} | {statistics.median(medium):g} | "
            f"**{fmt(g)}** ({word}) | {ratio:.4f} | {fmt(s)} | {share * 100:.0f} % | "
            f"{fmt(paired(rows[4], best)) if extra else ''} |"
        )
    if shares:
        print(f"\nmean share of the per-plant search's gain on the held-out plants with room: {statistics.fmean(shares) * 100:.0f} %")


if __name__ == "__main__":
    main()
