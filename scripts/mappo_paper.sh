#!/usr/bin/env bash
# The paper's experiments on the MAPPO recipe's machinery (docs/results.md,
# "The paper's experiments with the MAPPO recipe"): every configuration of
# the paper's table (vanilla; assisted by Low, Medium, High; hybrid with a
# joint and with separate critics; MARL*, a first run's checkpoint assisting
# a second) trained with `train --recipe mappo` and its defaults (150
# updates of 8 episodes, time-discounted GAE, a centralised critic on the
# global state, CleanRL's stabilisers), from scratch (`--warm none`) as the
# paper's actors start, then evaluated on the 150 held-out seeds 0..149,
# non-assisted (NA) and assisted, paired against the heuristic of the row.
# Rows marked "ours" start as the assistant instead (`--warm X`).
#
#   scripts/mappo_paper.sh [OUTDIR]        (default: out/mappo_paper)
#   scripts/marl_table.py OUTDIR --mappo   (prints the table)
#
# About 5 minutes per configuration on 2 cores (paper.ron, hour-long
# episodes). With SKIP_DONE=1, finished trainings and evaluations are kept.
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

evaluate() { # name, baseline heuristic
    local name=$1 base=$2
    for mode in na assisted; do
        if [ -n "${SKIP_DONE:-}" ] && [ -f "$out/$name.$mode.json" ]; then
            continue
        fi
        local extra=()
        [ "$mode" = assisted ] && extra=(--assist)
        "$bin" eval "${lay[@]}" --seeds 150 --quiet --policies "$base,$out/$name.safetensors" --baseline "$base" \
            --json "$out/$name.$mode.json" "${extra[@]}" >"$out/$name.$mode.txt"
        echo "-- $name ($mode) vs $base" >&2
        cat "$out/$name.$mode.txt" >&2
    done
}

if [ -z "${SKIP_DONE:-}" ] || [ ! -f "$out/heuristics.json" ]; then
    "$bin" eval "${lay[@]}" --seeds 150 --quiet --policies random,low,medium,high --baseline high \
        --json "$out/heuristics.json" | tee "$out/heuristics.txt" >&2
fi

# The paper's rows: actors from scratch; MARL + X learns at the incoming
# points (the junctions follow the junction rule), hybrid at both.
scratch=(--warm none)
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

# Ours: the same configurations started as their assistant.
if [ "${EXTRAS:-1}" = 1 ]; then
    train mappo_low_warm --warm low --ppo-learn incoming --ppo-assist low
    train mappo_high_warm --warm high --ppo-learn incoming --ppo-assist high
    train mappo_hybrid_separate_warm --warm high --ppo-assist high --ppo-critic separate
    evaluate mappo_low_warm low
    evaluate mappo_high_warm high
    evaluate mappo_hybrid_separate_warm high
fi
