#!/usr/bin/env bash
# Reproduces layouts/paper.ron: the paper's plant fitted to its table
# (docs/calibration.md). The log in docs/calibration/paper/ holds the 10
# iterations of the shipped fit, so this finishes them at once and only
# re-runs the final tuning and the held-out evaluation; raise ITERS to go on
# searching from there (same seed, same candidates as an uninterrupted run).
set -euo pipefail
cd "$(dirname "$0")/.."
ITERS="${ITERS:-10}"
cargo run --release -- calibrate --layout layouts/paper_base.ron \
  --target layouts/targets/paper_table.ron --out layouts/paper.ron --name paper \
  --log docs/calibration/paper/paper.log.jsonl --report-dir docs/calibration/paper \
  --iters "$ITERS" --population 16 --elite 4 --seed 1 \
  --free 'loop[L1].length=150..400' --free 'loop[L2].length=150..400' --free 'loop[L3].length=150..400' \
  --free conveyor.speed=0.8..2.0 --free connector.length=4..40 --free connector.cap=2..12 \
  --free incoming.arrivals_per_hour=400..1000 --free orders.per_hour=1500..3500 \
  --free 'node[O1].demand_weight=0.02..0.5' --free 'node[O2].demand_weight=0.02..0.5' \
  --free 'node[O3].demand_weight=0.02..0.5' --free 'node[O4].demand_weight=0.02..0.5' \
  --free 'node[O5].demand_weight=0.02..0.5' --free 'node[O6].demand_weight=0.02..0.5' \
  --free storage.initial_stock=5..40
