#!/usr/bin/env python3
"""Regenerates the per-plant table of docs/results.md ("Results by plant").

For every plant: the four heuristics (tuned Medium and High) on the 150
held-out seeds 0..149, the clairvoyant rollout bound (`headroom --only
bound`, seeds 0..9), `headroom --only linear` (the best linear rule of a
20 x 32 search, on the same seeds), the default recipe (`train`, no flags)
and the paper's recipe (`train --recipe paper`, 300 episodes), each paired
against tuned High on the same seeds.

    scripts/plant_results.py [OUTDIR] [PLANT ...]   (default: out/results, all plants)

Run from the repository root after `cargo build --release`. Each step's JSON
(and checkpoint) goes to OUTDIR/<plant>/; a step whose output exists is not
run again, so an interrupted run continues where it stopped. About 40 min on
2 cores for all plants.
"""
import json
import os
import subprocess
import sys

BIN = "./target/release/mhs-des"
PLANTS = [
    # (name, layout, role)
    ("three_loop", "layouts/three_loop.ron", "reference"),
    ("paper", "layouts/paper.ron", "reference"),
    ("ring4", "layouts/ring4.ron", "dev"),
    ("family_ring3a", "layouts/family_ring3a.ron", "dev"),
    ("family_ring5a", "layouts/family_ring5a.ron", "dev"),
    ("family_chain5a", "layouts/family_chain5a.ron", "dev"),
    ("holdout_chain4a", "layouts/holdout_chain4a.ron", "held-out"),
    ("holdout_ring4a", "layouts/holdout_ring4a.ron", "held-out"),
]
SEEDS = "150"
# The clairvoyant rollout bound (look 600 s, the 5 storages of lowest In
# besides the base's) costs thousands of episodes per seed: 10 seeds.
BOUND_SEEDS = "10"


def sh(args, out):
    """Runs `mhs-des ARGS` unless `out` exists; writes to a temporary name
    first so a killed step leaves nothing that looks done."""
    if os.path.exists(out):
        return
    print("+", " ".join(args), file=sys.stderr, flush=True)
    subprocess.run([BIN] + args, check=True, stdout=subprocess.DEVNULL)


def plant_rows(outdir, name, layout):
    d = os.path.join(outdir, name)
    os.makedirs(d, exist_ok=True)
    search = os.path.join(d, "search.safetensors")
    paper = os.path.join(d, "paper.safetensors")
    linear = os.path.join(d, "linear.json")
    sh(["train", "--layout", layout, "--quiet", "--out", search], search)
    sh(["train", "--recipe", "paper", "--layout", layout, "--quiet", "--out", paper], paper)
    sh(["headroom", "--layout", layout, "--only", "linear", "--seeds", SEEDS, "--quiet",
        "--json", linear + ".tmp"], linear)
    if os.path.exists(linear + ".tmp"):
        os.replace(linear + ".tmp", linear)
    bound = os.path.join(d, "bound.json")
    sh(["headroom", "--layout", layout, "--only", "bound", "--seeds", BOUND_SEEDS, "--quiet",
        "--json", bound + ".tmp"], bound)
    if os.path.exists(bound + ".tmp"):
        os.replace(bound + ".tmp", bound)
    ev = os.path.join(d, "eval.json")
    sh(["eval", "--layout", layout, "--seeds", SEEDS, "--baseline", "high", "--quiet",
        "--policies", f"random,low,medium,high,{search},{paper}", "--json", ev + ".tmp"], ev)
    if os.path.exists(ev + ".tmp"):
        os.replace(ev + ".tmp", ev)
    e = json.load(open(ev))
    lin = json.load(open(linear))["linear"]["result"]
    info = subprocess.run([BIN, "checkpoint", "info", "--json", search], check=True,
                          capture_output=True, text=True).stdout
    record = json.loads(info)["record"]
    b = json.load(open(bound))["bound"]["result"]
    return e, lin, b, {c["against"]: c for c in record["held_out"]}


def pct(s):
    v = s["vs_baseline"]
    return v["pct"]["mean"], v["pct"]["lo"], v["pct"]["hi"], v["wins"], v["losses"]


def main():
    args = [a for a in sys.argv[1:]]
    outdir = args[0] if args else "out/results"
    only = set(args[1:])
    print("| plant | role | Random | Low | Medium | High | bound vs High (10 seeds) | linear rule vs High | "
          "default recipe vs High | median ratio | vs best tuned heuristic | share of linear gain | "
          "paper recipe vs High |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, layout, role in PLANTS:
        if only and name not in only:
            continue
        e, lin, bnd, held = plant_rows(outdir, name, layout)
        by = {s["label"]: s for s in e["summaries"]}
        med = {k: by[k]["throughput"]["median"] for k in ["random", "low", "medium", "high"]}
        labels = [s["label"] for s in e["summaries"]]
        search = by[labels[4]]
        paper = by[labels[5]]
        m, lo, hi, w, l = pct(search)
        mm = pct(by["medium"])[0]
        best = "high" if mm <= 0 else "medium"
        # Paired against the best tuned heuristic: the checkpoint's own
        # held-out record (the same seeds 0..149).
        vb = held[best]
        lv = lin["vs_base"]
        bv = bnd["vs_base"]
        lin_gain = lv["pct"]["mean"]
        share = 100.0 * m / lin_gain if lin_gain > 0 else float("nan")
        ratio = search["throughput"]["median"] / med["high"]
        pm, plo, phi, pw, pl = pct(paper)
        print(f"| {name} | {role} | {med['random']:g} | {med['low']:g} | {med['medium']:g} | "
              f"{med['high']:g} | {bv['pct']['mean']:+.2f} % [{bv['pct']['lo']:+.2f}, {bv['pct']['hi']:+.2f}] "
              f"{bv['wins']}/{bv['losses']} | {lin_gain:+.2f} % [{lv['pct']['lo']:+.2f}, {lv['pct']['hi']:+.2f}] "
              f"{lv['wins']}/{lv['losses']} | **{m:+.2f} %** [{lo:+.2f}, {hi:+.2f}] {w}/{l} | "
              f"{ratio:.4f} | {vb['paired_pct']:+.2f} % {vb['wins']}/{vb['losses']} ({best}) | {share:.0f} % | "
              f"{pm:+.2f} % [{plo:+.2f}, {phi:+.2f}] {pw}/{pl} |")


if __name__ == "__main__":
    main()
