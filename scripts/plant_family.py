#!/usr/bin/env python3
"""Generate a family of mhs-des plant layouts (RON) for headroom studies.

Every plant is a function of (--seed, --index) and the optional overrides;
the same arguments always give the same file, byte for byte. Standard
library only.

Features drawn per plant (all recorded in the file's comment header):

* topology: ``chain`` (L1 - L2 - ... - Ln, a pair of one-way connectors
  between neighbours, like three_loop) or ``ring`` (one-way ring
  L1 -> L2 -> ... -> Ln -> L1, like ring4); 2..6 loops (rings 3..6);
* uneven loop lengths: every loop has its own node spacing;
* incoming / storage / outgoing counts, spread unevenly over the loops
  (incoming points on a subset of the loops only);
* demand skew: outgoing demand_weight geometric, w_k ~ skew^-k, shuffled
  over the outgoing points, then clipped so that no outgoing point is
  offered more than 85 % of its unloading rate (orders are lowered where
  even an even split would exceed it);
* tight connectors: some connectors get a small cap and/or a long length;
* load: goods rate per incoming point, orders per hour against the goods,
  pallets as a share of the loop capacity.

Usage:

    python3 scripts/plant_family.py --seed 23 --index 4 --out /tmp/family
    python3 scripts/plant_family.py --seed 23 --index 6 --name family_ring5a \\
        --out layouts
    python3 scripts/plant_family.py --seed 23 --count 12 --out /tmp/family

Overrides (each is written into the header's command line): --topology,
--loops, --incoming, --storages, --outgoing, --tight, --skew, --horizon.
Prints one line per file: path and its features.
"""

import argparse
import os
import random
import sys

PITCH = 1.25
SPEED = 1.25
MAX_OUT_LOAD = 0.85


def clip_weights(w, cap):
    """Weights summing to 1 with none above cap (water-filling)."""
    w = list(w)
    fixed = [False] * len(w)
    while True:
        free = sum(x for x, f in zip(w, fixed) if not f)
        room = 1.0 - sum(cap for f in fixed if f)
        scaled = [cap if f else x * room / free for x, f in zip(w, fixed)]
        over = [i for i, x in enumerate(scaled) if not fixed[i] and x > cap + 1e-12]
        if not over:
            return scaled
        for i in over:
            fixed[i] = True


def fmt(x):
    """A short decimal for RON (always with a point)."""
    s = ("%.3f" % x).rstrip("0")
    if s.endswith("."):
        s += "0"
    return s


def split_counts(total, n, rng, at_least=0, weights=None):
    """Split `total` items over `n` bins, unevenly, each bin >= at_least."""
    counts = [at_least] * n
    left = total - at_least * n
    if left < 0:
        raise ValueError("cannot give %d bins %d each from %d" % (n, at_least, total))
    if weights is None:
        weights = [rng.uniform(0.4, 1.6) for _ in range(n)]
    for _ in range(left):
        r = rng.uniform(0, sum(weights))
        acc = 0.0
        for i, w in enumerate(weights):
            acc += w
            if r <= acc:
                counts[i] += 1
                break
        else:
            counts[-1] += 1
    return counts


def draw(seed, index, ov):
    """All the plant's parameters, from (seed, index) and the overrides."""
    rng = random.Random(seed * 100003 + index)
    p = {}
    # Every scalar is drawn first and overridden after, so an override
    # changes as little else as possible.
    topo = rng.choice(["chain", "ring"])
    p["topology"] = ov.topology or topo
    nl = rng.randint(3 if p["topology"] == "ring" else 2, 6)
    p["loops"] = ov.loops if ov.loops is not None else nl
    n = p["loops"]
    if p["topology"] == "ring" and n < 3:
        raise SystemExit("a ring needs at least 3 loops")
    if n < 2 or n > 6:
        raise SystemExit("2..6 loops")
    x = rng.randint(2, min(4, n + 1))
    p["incoming"] = ov.incoming if ov.incoming is not None else x
    x = rng.randint(3 * n, 5 * n)
    p["storages"] = ov.storages if ov.storages is not None else x
    x = rng.randint(max(2, n - 1), n + 2)
    p["outgoing"] = ov.outgoing if ov.outgoing is not None else x
    x = rng.choice([1.0, 1.5, 2.0, 3.0])
    p["skew"] = ov.skew if ov.skew is not None else x
    n_conn = n if p["topology"] == "ring" else 2 * (n - 1)
    x = rng.randint(1, max(1, n_conn // 2))
    p["tight"] = ov.tight if ov.tight is not None else x
    p["horizon_s"] = ov.horizon or 1800.0

    # Loop geometry: own spacing per loop (uneven lengths).
    p["spacing"] = [rng.choice([8.0, 10.0, 12.0, 15.0, 18.0, 22.0]) for _ in range(n)]
    # Incoming points on a subset of the loops (at most one loop gets 2+).
    inc_loops = sorted(rng.sample(range(n), min(n, p["incoming"])))
    inc = [0] * n
    for k in range(p["incoming"]):
        inc[inc_loops[k % len(inc_loops)]] += 1
    p["inc_per_loop"] = inc
    p["sto_per_loop"] = split_counts(p["storages"], n, rng, at_least=1)
    p["out_per_loop"] = split_counts(p["outgoing"], n, rng, at_least=0)
    # Every loop without an outgoing point is fine; at least one has one.
    # Point order on a loop: storages and outgoing points interleaved?
    p["mix"] = [rng.random() < 0.35 for _ in range(n)]

    # Demand: geometric weights, shuffled over the outgoing points.
    w = [p["skew"] ** (-k) for k in range(p["outgoing"])]
    rng.shuffle(w)
    tot = sum(w)
    p["weights_raw"] = [x / tot for x in w]

    # Connectors: normal ones 8..16 m, cap 6; tight ones cap 2..3 and/or long.
    conns = []
    if p["topology"] == "ring":
        for a in range(n):
            conns.append((a, (a + 1) % n))
    else:
        for a in range(n - 1):
            conns.append((a, a + 1))
            conns.append((a + 1, a))
    tight = set(rng.sample(range(len(conns)), min(p["tight"], len(conns))))
    cdesc = []
    for ci, (a, b) in enumerate(conns):
        if ci in tight:
            length = rng.choice([12.0, 20.0, 30.0, 40.0])
            cap = rng.choice([2, 3])
        else:
            length = rng.choice([8.0, 10.0, 12.0, 16.0])
            cap = min(6, int(length / PITCH + 1e-9))
        cdesc.append((a, b, length, cap))
    p["connectors"] = cdesc

    # Load.
    p["goods_per_point"] = rng.choice([540.0, 600.0, 640.0, 680.0])
    p["order_ratio"] = rng.choice([0.85, 0.9, 0.95, 1.0])
    p["pallet_share"] = rng.choice([0.45, 0.55, 0.65, 0.75])
    p["stock"] = rng.choice([8, 12, 16, 20])
    p["sto_buffer"] = rng.choice([3, 4, 6])
    p["out_buffer"] = rng.choice([4, 6, 8])
    p["in_buffer"] = rng.choice([3, 4])
    return p


def loop_nodes(p, li):
    """Names and kinds of loop li's nodes, in travel order (no positions)."""
    n = p["loops"]
    L = li + 1
    nodes = []
    conns = p["connectors"]
    merges_in = [(a, b) for (a, b, _, _) in conns if b == li]
    junctions_out = [(a, b) for (a, b, _, _) in conns if a == li]
    # Merge(s) first (from the previous loop first), then the points, then
    # the junctions; in a chain the merge from the next loop sits between the
    # two junctions, as in three_loop.
    merges_in.sort(key=lambda ab: (ab[0] > li, ab[0]))
    junctions_out.sort(key=lambda ab: (ab[1] < li, ab[1]))
    first_merge = merges_in[:1]
    late_merges = merges_in[1:]
    for (a, b) in first_merge:
        nodes.append(("M%d%d" % (a + 1, b + 1), "Merge"))
    pts = []
    counters = p["_counters"]
    for _ in range(p["inc_per_loop"][li]):
        counters["I"] += 1
        pts.append(("I%d" % counters["I"], "Incoming"))
    body = []
    for _ in range(p["sto_per_loop"][li]):
        counters["S"] += 1
        body.append(("S%d" % counters["S"], "Storage"))
    outs = []
    for _ in range(p["out_per_loop"][li]):
        counters["O"] += 1
        outs.append(("O%d" % counters["O"], "Outgoing"))
    if p["mix"][li] and outs:
        # Outgoing points in the middle of the storages.
        half = len(body) // 2
        body = body[:half] + outs + body[half:]
    else:
        body = body + outs
    nodes += pts + body
    # Junctions, with the later merges in between.
    for k, (a, b) in enumerate(junctions_out):
        nodes.append(("J%d%d" % (a + 1, b + 1), "Junction"))
        if k < len(late_merges):
            a2, b2 = late_merges[k]
            nodes.append(("M%d%d" % (a2 + 1, b2 + 1), "Merge"))
    for (a2, b2) in late_merges[len(junctions_out):]:
        nodes.append(("M%d%d" % (a2 + 1, b2 + 1), "Merge"))
    return nodes


def build(p):
    """The layout's loops with positions, and its loop capacity."""
    p["_counters"] = {"I": 0, "S": 0, "O": 0}
    loops = []
    cap_total = 0
    out_idx = 0
    for li in range(p["loops"]):
        nodes = loop_nodes(p, li)
        sp = p["spacing"][li]
        placed = []
        for k, (name, kind) in enumerate(nodes):
            placed.append((name, kind, k * sp))
        length = len(nodes) * sp
        # A little extra on the way back to the origin, so lengths differ more.
        length += sp
        for k in range(len(placed)):
            a = placed[k][2]
            b = placed[k + 1][2] if k + 1 < len(placed) else length
            cap_total += int((b - a) / PITCH + 1e-9)
        rows = []
        for name, kind, at in placed:
            extra = ""
            if kind == "Outgoing":
                extra = ", demand_weight: %s" % fmt(p["weights"][out_idx])
                out_idx += 1
            rows.append('            (name: "%s", at: %s, kind: %s%s),' % (name, fmt(at), kind, extra))
        loops.append(("L%d" % (li + 1), length, rows))
    return loops, cap_total


def render(p, name, cmd):
    goods = p["goods_per_point"] * p["incoming"]
    orders = goods * p["order_ratio"]
    # No outgoing point is offered more than MAX_OUT_LOAD of its unloading
    # rate (600/h at 6 s): the skew is clipped (water-filling), and where
    # even an even split exceeds it the orders are lowered.
    cap_each = MAX_OUT_LOAD * 600.0
    orders = min(orders, cap_each * p["outgoing"])
    p["weights"] = clip_weights(p["weights_raw"], cap_each / orders)
    loops, cap_total = build(p)
    pallets = max(4, int(round(p["pallet_share"] * cap_total)))
    caps = ", ".join(
        "L%d->L%d %s m cap %d" % (a + 1, b + 1, fmt(l), c) for (a, b, l, c) in p["connectors"]
    )
    lengths = ", ".join("%s %s m" % (ln, fmt(L)) for (ln, L, _) in loops)
    wts = ", ".join(fmt(w) for w in p["weights"])
    out = []
    out.append("// %s: generated by `%s`" % (name, cmd))
    out.append("// (scripts/plant_family.py; deterministic from the seed, the index and the overrides).")
    out.append("// Features: %s of %d loops; %d incoming (per loop %s), %d storages (per loop %s),"
               % (p["topology"], p["loops"], p["incoming"], p["inc_per_loop"], p["storages"], p["sto_per_loop"]))
    out.append("//   %d outgoing (per loop %s), demand skew %s (weights %s; max/min %s after clipping)."
               % (p["outgoing"], p["out_per_loop"], fmt(p["skew"]), wts,
                  fmt(max(p["weights"]) / min(p["weights"]))))
    out.append("// Loops: %s (loop capacity %d places); pallets %d (%d %% of it)."
               % (lengths, cap_total, pallets, round(100 * pallets / cap_total)))
    out.append("// Connectors (%d tight): %s." % (p["tight"], caps))
    out.append("// Load: goods %s/h per incoming point (%s/h), orders %s/h (%s x goods; drawn %s x, capped at %s/h per outgoing point)."
               % (fmt(p["goods_per_point"]), fmt(goods), fmt(orders), fmt(orders / goods),
                  fmt(p["order_ratio"]), fmt(cap_each)))
    out.append("#![enable(implicit_some)]")
    out.append("Layout(")
    out.append('    name: "%s",' % name)
    out.append("    horizon_s: %s," % fmt(p["horizon_s"]))
    out.append("    pallets: %d," % pallets)
    out.append("    conveyor: (speed: %s, pitch: %s)," % (fmt(SPEED), fmt(PITCH)))
    out.append("    incoming: (process_s: 5.0, buffer: %d, arrivals_per_hour: %s),"
               % (p["in_buffer"], fmt(p["goods_per_point"])))
    out.append("    storage: (process_s: 10.0, buffer: %d, initial_stock: %d),"
               % (p["sto_buffer"], p["stock"]))
    out.append("    outgoing: (process_s: 6.0, buffer: %d)," % p["out_buffer"])
    out.append("    junction: (process_s: 0.5),")
    out.append("    orders: (per_hour: %s)," % fmt(orders))
    out.append("    loops: [")
    for ln, L, rows in loops:
        out.append('        (name: "%s", length: %s, nodes: [' % (ln, fmt(L)))
        out.extend(rows)
        out.append("        ]),")
    out.append("    ],")
    out.append("    // Junction agents are numbered in this order.")
    out.append("    connectors: [")
    for (a, b, l, c) in p["connectors"]:
        out.append('        (from: "J%d%d", to: "M%d%d", length: %s, cap: %d),'
                   % (a + 1, b + 1, a + 1, b + 1, fmt(l), c))
    out.append("    ],")
    out.append(")")
    summary = "%s n=%d in=%d sto=%d out=%d pallets=%d skew=%s tight=%d caps=[%s]" % (
        p["topology"], p["loops"], p["incoming"], p["storages"], p["outgoing"], pallets,
        fmt(p["skew"]), p["tight"], ",".join(str(c) for (_, _, _, c) in p["connectors"]))
    return "\n".join(out) + "\n", summary


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=23)
    ap.add_argument("--index", type=int, default=0, help="family index (first one with --count)")
    ap.add_argument("--count", type=int, default=1, help="this many consecutive indices")
    ap.add_argument("--name", help="layout name and file stem (default fam_s<seed>_<index>)")
    ap.add_argument("--out", default=".", help="output folder")
    ap.add_argument("--topology", choices=["chain", "ring"])
    ap.add_argument("--loops", type=int)
    ap.add_argument("--incoming", type=int)
    ap.add_argument("--storages", type=int)
    ap.add_argument("--outgoing", type=int)
    ap.add_argument("--tight", type=int, help="connectors made tight (cap 2-3, often long)")
    ap.add_argument("--skew", type=float, help="demand skew: weights ~ skew^-k")
    ap.add_argument("--horizon", type=float, help="episode seconds (default 1800)")
    a = ap.parse_args(argv)
    if a.name and a.count != 1:
        ap.error("--name needs --count 1")
    os.makedirs(a.out, exist_ok=True)
    for idx in range(a.index, a.index + a.count):
        name = a.name or "fam_s%d_%d" % (a.seed, idx)
        cmd = ["python3 scripts/plant_family.py", "--seed %d" % a.seed, "--index %d" % idx]
        for opt in ["topology", "loops", "incoming", "storages", "outgoing", "tight", "skew", "horizon"]:
            v = getattr(a, opt)
            if v is not None:
                cmd.append("--%s %s" % (opt, v))
        if a.name:
            cmd.append("--name %s" % a.name)
        p = draw(a.seed, idx, a)
        text, summary = render(p, name, " ".join(cmd))
        path = os.path.join(a.out, name + ".ron")
        with open(path, "w") as f:
            f.write(text)
        print("%s\t%s" % (path, summary))


if __name__ == "__main__":
    main(sys.argv[1:])
