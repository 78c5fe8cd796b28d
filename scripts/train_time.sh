#!/usr/bin/env bash
# Wall time of a full 300-episode training on three_loop (the issue's target:
# <= 3 minutes on the 2-core development machine). Prints `time`'s report and
# the trainer's own split (collect / update / eval).
#
#   scripts/train_time.sh [extra train flags...]
#   scripts/train_time.sh --hybrid --critic separate
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
out="${TMPDIR:-/tmp}/mhs_train_time.safetensors"
time ./target/release/mhs-des train --recipe paper --episodes 300 --assist high --quiet --out "$out" "$@"
