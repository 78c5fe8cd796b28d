#!/usr/bin/env bash
# Produces every output that the functions split for issue 20 (item 5) feed:
# sweep/analyze/timeline plots, layout checks and their errors, parameter
# errors, checkpoint info, a tiny MAPPO training and a tiny calibration.
# Run it with two binaries and compare OUTDIR/SHA256SUMS: a split that changes
# no behaviour leaves every hash as it was.
# Usage: scripts/split_identity.sh BIN OUTDIR   (run from the repository root)
set -u
BIN=$(realpath "$1")
OUT=$(realpath -m "$2")
rm -rf "$OUT" && mkdir -p "$OUT" && cd "$OUT" || exit 1
ROOT=$(cd - >/dev/null && pwd)
L=$ROOT/layouts
# Every step records its exit status too: errors must stay the same errors.
step() { local name=$1; shift; "$BIN" "$@" >"$name.out" 2>"$name.err"; echo $? >"$name.rc"; }

step sweep sweep --hours 0.2 --seeds 4 --set pallets=300..500:100 --set connector.cap=2,6 \
  --svg sweep.svg --csv sweep.csv --json sweep.json --threads 1
# Skipped (invalid) grid points: gaps, single-point runs, several panels, --x.
step sweep_gap sweep --hours 0.1 --seeds 3 --layout "$L/tiny.ron" --set 'node[S2].at=25,30,60,75' \
  --svg sweep_gap.svg --csv sweep_gap.csv --threads 1
step sweep_panels sweep --hours 0.1 --seeds 3 --layout "$L/tiny.ron" --set 'node[S2].at=25,30,75' \
  --set storage.buffer=2,3,4 --set pallets=6,8 --x storage.buffer --svg sweep_panels.svg --threads 1
step analyze3 analyze --seeds 6 --hours 0.5 --json analyze3.json --csv analyze3.csv --svg analyze3.svg --threads 1
step analyze4 analyze --seeds 6 --hours 0.5 --layout "$L/ring4.ron" --json analyze4.json --csv analyze4.csv --svg analyze4.svg --threads 1
step runa run --trace a.csv --policy high
step runb run --trace b.csv --policy medium
step timeline timeline a.csv b.csv --svg t.svg

for f in "$L"/*.ron "$ROOT"/tests/layouts/*.ron; do
  step "check_$(basename "$(dirname "$f")")_$(basename "$f" .ron)" layout check "$f"
done
# Mutants of tiny.ron, one broken field each (as tests/layout_errors.rs makes them).
i=0
while IFS='|' read -r from to; do
  i=$((i + 1))
  python3 - "$L/tiny.ron" "$from" "$to" "mut$i.ron" <<'PY'
import sys
src, a, b, dst = sys.argv[1:]
t = open(src).read()
assert t.count(a) == 1, a
open(dst, "w").write(t.replace(a, b, 1))
PY
  step "check_mut$i" layout check "mut$i.ron"
done <<'MUT'
pitch: 1.25|pitch: 1e-9
speed: 1.25|speed: 1e-17
horizon_s: 600.0|horizon_s: 1e308
arrivals_per_hour: 120.0|arrivals_per_hour: 1e12
per_hour: 90.0|per_hour: 1e7
process_s: 10.0|process_s: 9.3e17
(process_s: 0.5)|(process_s: 1e300)
buffer: 3, initial|buffer: 4294967295, initial
initial_stock: 2|initial_stock: 4294967295
length: 100.0|length: 999999.0
pitch: 1.25|pitch: 0.5
demand_weight: 1.0|demand_weight: 1e300
"S1"|"I1"
"L1"|""
connectors: []|connectors: [(from: "Q", to: "R", length: 12.0, cap: 6)]
at: 25.0|at: 250.0
kind: Outgoing, demand_weight: 1.0|kind: Outgoing, demand_weight: 0.0
MUT

# Parameter errors of --set (params resolve/apply) and a few good sets.
j=0
for s in nosuch=1 pallets=abc pallets=-5 pallets=1e12 conveyor.speed=0 connector.cap=2 \
  'loop[L9].length=5' 'node[ZZ].buffer=3' 'node[S1].stock=-1' 'loop[0].speed=1e9' \
  'connector[J99].cap=3' demand_scale=-1 horizon_s=0 storage.buffer=0..5 \
  'node[S1].at=1e9' 'connector[0].length=0.1' incoming.arrivals_per_hour=1e12 \
  'loop[L1].length=50' 'node[S1].demand_weight=2' orders.per_hour=10..5; do
  j=$((j + 1))
  step "set$j" sweep --hours 0.05 --seeds 1 --layout "$L/tiny.ron" --set "$s" --csv "set$j.csv" --threads 1
done
step set_ring sweep --hours 0.05 --seeds 1 --layout "$L/ring4.ron" --set 'connector[0].cap=1,3' \
  --set 'node[S3].buffer=2' --set 'loop[1].speed=1.5' --set arrival_scale=0.5 --csv set_ring.csv --threads 1

for f in "$ROOT"/policies/*.safetensors "$ROOT"/policies/*/marl.safetensors; do
  step "ckpt_$(basename "$(dirname "$f")")_$(basename "$f" .safetensors)" checkpoint info "$f"
done

step train train --recipe paper --episodes 4 --batch 2 --epochs 2 --minibatches 2 --eval-every 2 \
  --eval-seeds 2 --seed 7 --threads 1 --quiet --out tiny_marl.safetensors
step ckpt_tiny checkpoint info tiny_marl.safetensors

cat >target.ron <<'T'
Target(
    seeds: (base: 0, count: 3),
    hours: Some(0.3),
    tune: Some((heuristics: ["medium", "high"], seeds: (base: 2000000, count: 2), grid: Coarse)),
    policies: [
        (policy: "random", stats: [(stat: Median, value: 60.0), (stat: Q1, value: 55.0, weight: 0.5)]),
        (policy: "medium", stats: [(stat: Median, value: 70.0), (stat: Mean, kpi: Shipped, value: 30.0)]),
    ],
)
T
step calib calibrate --layout "$L/tiny.ron" --target target.ron --out fit/fitted.ron \
  --free orders.per_hour=50..150 --free storage.process_s=5..15 --iters 2 --population 4 --elite 2 \
  --holdout 3 --final-tune-seeds 2 --threads 1
# The fitted plant's constants: ./policies/fitted/ (the working folder) before
# issue 20's search, fit/policies/fitted/ (beside fit/fitted.ron) since; kept
# as fit/tuned/ so that both compare.
for d in policies/fitted fit/policies/fitted; do [ -d "$d" ] && mv "$d" fit/tuned; done
rm -rf policies fit/policies
# Wall times are the one thing allowed to differ between runs: in the
# summary lines, the training CSV's last two columns (decisions/s, seconds)
# and the training SVG, which plots them (left out).
for f in *.err *.out; do sed -E -i '/episodes|trained|simulated in/s/[0-9]+([.][0-9]+)? m?s\b/T s/g' "$f"; done
sed -E -i 's/,[^,]*,[^,]*$//' tiny_marl.csv
rm -f tiny_marl.svg
sha256sum $(find . -type f ! -name SHA256SUMS | sort) >SHA256SUMS
wc -l <SHA256SUMS
