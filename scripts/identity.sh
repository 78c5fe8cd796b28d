#!/usr/bin/env bash
# Hashes the outputs that a refactor must leave bit-identical: eval CSVs on
# three plants, headroom JSON, run --events-out logs, run --json, run --trace.
# Usage: scripts/identity.sh [BINARY] [OUTDIR]  (defaults: target/release/mhs-des, a temp dir)
# Compare two binaries: diff <(scripts/identity.sh A) <(scripts/identity.sh B)
set -euo pipefail
BIN=${1:-target/release/mhs-des}
OUT=${2:-$(mktemp -d)}
mkdir -p "$OUT"
T=${THREADS:-2}
cd "$(dirname "$0")/.."
for l in three_loop paper ring4; do
  pol=high,medium,low,random
  [ -f "policies/$l/marl.safetensors" ] && pol=$pol,marl
  "$BIN" eval --layout "layouts/$l.ron" --policies "$pol" --seeds 24 --threads "$T" --quiet \
    --csv "$OUT/eval_$l.csv" >/dev/null
done
"$BIN" eval --layout layouts/three_loop.ron --policies high,random --junction junction-random \
  --seeds 8 --threads "$T" --quiet --csv "$OUT/eval_jrandom.csv" >/dev/null
"$BIN" headroom --layout layouts/ring4.ron --hours 0.25 --look 60 --k 2 --junctions --seeds 2 \
  --train-seeds 2 --iters 2 --population 4 --elite 2 --threads "$T" --quiet \
  --json "$OUT/headroom_ring4.json" >/dev/null
"$BIN" headroom --layout layouts/ring4.ron --hours 0.25 --look 60 --k 1 --futures 2 --seeds 1 \
  --only bound --threads "$T" --quiet --json "$OUT/headroom_ring4_futures.json" >/dev/null
for l in three_loop ring4; do
  "$BIN" run --layout "layouts/$l.ron" --seed 3 --events-out "$OUT/events_$l.csv" >/dev/null
  "$BIN" run --layout "layouts/$l.ron" --seed 5 --json >"$OUT/run_$l.json"
  "$BIN" run --layout "layouts/$l.ron" --seed 7 --trace "$OUT/trace_$l.csv" >/dev/null
done
"$BIN" run --layout layouts/ring4.ron --policy marl --seed 2 --json >"$OUT/run_ring4_marl.json"
"$BIN" run --layout layouts/ring4.ron --policy marl --seed 2 --trace "$OUT/trace_ring4_marl.csv" >/dev/null
# The summary's first line says how long it took: left out.
"$BIN" run --layout layouts/three_loop.ron --seed 1 | sed 1d >"$OUT/run_three_loop.txt"
for l in three_loop ring4; do
  "$BIN" analyze --layout "layouts/$l.ron" --seeds 4 --threads "$T" --quiet --json "$OUT/analyze_$l.json" \
    --csv "$OUT/analyze_$l.csv" --svg "$OUT/analyze_$l.svg" | grep -v '^wrote' >"$OUT/analyze_$l.txt"
done
(cd "$OUT" && sha256sum -- *)
