#!/bin/sh
# Regenerates every figure and table of docs/what-if.md. Run from the
# repository root: sh docs/img/regenerate.sh
# Seeds are fixed, so the same code and policies/*.ron give the same files.
set -eu
cargo build --release
M=target/release/mhs-des
I=docs/img
mkdir -p out

# The plant.
$M layout draw layouts/three_loop.ron --svg $I/three_loop.svg

# Where we stand: four heuristics on the 150 evaluation seeds.
$M eval --policies random,low,medium,high --seeds 150 --quiet \
  --svg $I/eval_box.svg | tee $I/eval.txt

# How many pallets? Pallet count x connector cap, 40 points x 30 seeds x 2 policies.
$M sweep --set pallets=100..550:50 --set connector.cap=2,4,6,8 \
  --policies medium,high --seeds 30 --quiet \
  --csv $I/sweep_pallets.csv --svg $I/sweep_pallets.svg | tee $I/sweep_pallets.txt

# Which connector cap limits us? Cap 1..8 at three pallet counts.
$M sweep --set pallets=250,400,500 --set connector.cap=1..8 --x connector.cap \
  --policies medium,high --seeds 30 --quiet \
  --csv $I/sweep_cap.csv --svg $I/sweep_cap.svg | tee $I/sweep_cap.txt

# What binds at 500 pallets, and at 250?
$M analyze --policy high --seeds 30 --quiet --svg $I/analyze_500.svg | tee $I/analyze_500.txt
$M analyze --policy high --seeds 30 --quiet --set pallets=250 --svg $I/analyze_250.svg | tee $I/analyze_250.txt

# One run, drawn on the plant.
$M run --policy high --seed 0 --json > out/run_high_0.json
$M layout draw layouts/three_loop.ron --from-run out/run_high_0.json --svg $I/three_loop_busy.svg

# Decisions over the first ten minutes, Medium against High, seed 0.
$M run --policy medium --seed 0 --trace out/trace_medium_0.csv > /dev/null
$M run --policy high --seed 0 --trace out/trace_high_0.csv > /dev/null
$M timeline out/trace_medium_0.csv out/trace_high_0.csv --labels medium,high \
  --from-s 0 --to-s 600 --svg $I/timeline.svg
