#!/usr/bin/env bash
# The paper's experiments on the MAPPO recipe's machinery (docs/results.md,
# "The paper's experiments with the MAPPO recipe"): every configuration of
# the paper's table (vanilla; assisted by Low, Medium, High; hybrid with a
# joint and with separate critics; MARL*, a first run's checkpoint assisting
# a second) trained with `train --recipe mappo` and its defaults (150
# updates of 8 episodes, time-discounted GAE, a centralised critic on the
# global state, CleanRL's stabilisers), from scratch (`--warm none`) as the
# paper's actors start, then evaluated on the 150 held-out seeds 0..149,
# non-assisted (NA) and assisted, paired against the heuristic of the row;
# the two hybrids once more with run seed 1.
#
#   scripts/mappo_paper.sh [OUTDIR]        (default: out/mappo_paper)
#   scripts/marl_table.py OUTDIR --mappo   (prints the table)
#   scripts/mappo_claims.py OUTDIR         (the paper's claims, paired)
#
# 7 to 13 minutes per configuration on 2 cores (paper.ron, hour-long
# episodes; about 2 hours in all). With SKIP_DONE=1, finished trainings and
# evaluations are kept.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-out/mappo_paper}"
mkdir -p "$out"
if [ -z "${MHS_BIN:-}" ]; then cargo build --release --quiet; fi
bin="${MHS_BIN:-./target/release/mhs-des}"
lay=(--layout "${LAYOUT:-layouts/paper.ron}")

train() { # name, flags...
    local name=$1
    shift
    if [ -n "${SKIP_DONE:-}" ] && [ -f "$out/$name.safetensors" ]; then
        echo "== $name: already trained" >&2
        return
    fi
    echo "== train $name: $*" >&2
    "$bin" train --recipe mappo "${lay[@]}" --quiet --out "$out/$name.safetensors" "$@" \
        >"$out/$name.train.txt" 2>"$out/$name.train.log"
    cat "$out/$name.train.log" "$out/$name.train.txt" >&2
}

# shellcheck source=scripts/evaluate.sh
source scripts/evaluate.sh
evaluate() { # name, baseline heuristic
    evaluate_modes "$1" "$2" na assisted
}

evaluate_heuristics

# The paper's rows: actors from scratch; MARL + X learns at the incoming
# points (the junctions follow the junction rule), hybrid at both. The
# recipe's defaults as they were when the table was measured: the paper's
# 45 numbers' counterpart without the plant's static facts, and selection
# on greedy and sampled serving only.
scratch=(--warm none --ppo-facts false --ppo-junction-start 0.9 --ppo-serve-junctions false --ppo-entropy-arms none)
train mappo_scratch "${scratch[@]}" --ppo-learn incoming
train mappo_low "${scratch[@]}" --ppo-learn incoming --ppo-assist low
train mappo_medium "${scratch[@]}" --ppo-learn incoming --ppo-assist medium
train mappo_high "${scratch[@]}" --ppo-learn incoming --ppo-assist high
train mappo_hybrid_joint "${scratch[@]}" --ppo-assist high --ppo-critic joint
train mappo_hybrid_separate "${scratch[@]}" --ppo-assist high --ppo-critic separate
train mappo_hybrid_star "${scratch[@]}" --ppo-assist "$out/mappo_hybrid_separate.safetensors" --ppo-critic separate
evaluate mappo_scratch random
evaluate mappo_low low
evaluate mappo_medium medium
evaluate mappo_high high
evaluate mappo_hybrid_joint high
evaluate mappo_hybrid_separate high
evaluate mappo_hybrid_star high

# The two hybrids again with run seed 1: the critics' difference is of the
# size of the spread between runs.
train mappo_hybrid_joint_s1 "${scratch[@]}" --seed 1 --ppo-assist high --ppo-critic joint
train mappo_hybrid_separate_s1 "${scratch[@]}" --seed 1 --ppo-assist high --ppo-critic separate
evaluate mappo_hybrid_joint_s1 high
evaluate mappo_hybrid_separate_s1 high
