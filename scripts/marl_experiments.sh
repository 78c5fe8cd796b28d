#!/usr/bin/env bash
# Reproduces the paper's MARL experiments (docs/results.md) on three_loop,
# or with LAYOUT=layouts/paper.ron on the reconstructed plant (then: the
# paper's rows, our recipe's rows and the transfer study; EXTRAS are
# three_loop's only):
#
#   LAYOUT=layouts/paper.ron scripts/marl_experiments.sh out/paper
#
# On either plant it
# trains every configuration (300 episodes each unless a row says otherwise,
# seed 0), then evaluates each
# checkpoint on the 150 held-out seeds 0..149, non-assisted (NA) and
# assisted, paired against the heuristic it was trained with.
#
#   scripts/marl_experiments.sh [OUTDIR]      (default: out/marl)
#
# Extra training flags for every run can be given in $TRAIN_FLAGS; with
# SKIP_DONE=1, configurations whose training log is complete are not retrained
# and evaluations already written are not repeated.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-out/marl}"
mkdir -p "$out"
if [ -z "${MHS_BIN:-}" ]; then cargo build --release --quiet; fi
bin="${MHS_BIN:-./target/release/mhs-des}"
flags="${TRAIN_FLAGS:-}"
lay=()
if [ -n "${LAYOUT:-}" ]; then lay=(--layout "$LAYOUT"); fi
paper=0
case "${LAYOUT:-}" in *paper.ron) paper=1 ;; esac

train() { # name, flags...
    local name=$1
    shift
    if [ -n "${SKIP_DONE:-}" ] && [ -f "$out/$name.train.log" ] && grep -q '^trained' "$out/$name.train.log"; then
        echo "== $name: already trained" >&2
        return
    fi
    echo "== train $name: $*" >&2
    local eps=(--episodes 300)
    for a in "$@"; do [ "$a" = --episodes ] && eps=(); done
    # shellcheck disable=SC2086
    "$bin" train --recipe paper "${lay[@]}" "${eps[@]}" --quiet --out "$out/$name.safetensors" "$@" $flags 2>&1 | tee "$out/$name.train.log" >&2
}

# shellcheck source=scripts/evaluate.sh
source scripts/evaluate.sh
evaluate() { # name, baseline heuristic
    evaluate_modes "$1" "$2" na na-sampled assisted
}

evaluate_heuristics

train marl_scratch --assist none
train marl_low --assist low
train marl_medium --assist medium
train marl_high --assist high
train hybrid_high_joint --assist high --hybrid --critic joint
train hybrid_high_separate --assist high --hybrid --critic separate
train hybrid_star_separate --assist "$out/hybrid_high_separate.safetensors" --hybrid --critic separate

evaluate marl_scratch random
evaluate marl_low low
evaluate marl_medium medium
evaluate marl_high high
evaluate hybrid_high_joint high
evaluate hybrid_high_separate high
evaluate hybrid_star_separate high

if [ "$paper" = 1 ]; then
    EXTRAS=0
    # Our recipe on the paper plant: per-storage actors, one shared (so the
    # checkpoint moves to other plants), large batches, time-discounted
    # returns; imitation of High first, then PPO alone from there.
    ps=(--per-storage --share --time-horizon-s 120 --adv-norm --batch 16 --eval-sample --eval-every 32)
    train ps_high_imitation "${ps[@]}" --lr 3e-4 --assist high --imitation 1.0 --episodes 600
    train ps_finetune_na "${ps[@]}" --assist none --init "$out/ps_high_imitation.safetensors" \
        --lr 1e-4 --max-grad-norm 0.5 --episodes 600
    train ps_scratch "${ps[@]}" --lr 3e-4 --assist none --episodes 1200
    evaluate ps_high_imitation high
    evaluate ps_finetune_na high
    evaluate ps_scratch high
fi

# Beyond the paper (see docs/results.md): returns discounted by elapsed time
# instead of per decision, and junction-only learning with High at the
# incoming points.
if [ "${EXTRAS:-1}" = 1 ]; then
    train marl_high_time --assist high --time-horizon-s 120 --adv-norm
    train marl_scratch_time --assist none --time-horizon-s 60 --adv-norm --entropy 0.01
    train junctions_high --assist high --junctions-only
    evaluate marl_high_time high
    evaluate marl_scratch_time random
    evaluate junctions_high high
fi

# Shared actor weights per class (process id in the observation).
if [ "${EXTRAS:-1}" = 1 ]; then
    train marl_high_share --assist high --share
    train hybrid_high_separate_share --assist high --hybrid --critic separate --share
    evaluate marl_high_share high
    evaluate hybrid_high_separate_share high
fi

# Junction-only, second iteration (MARL*: the first junction actors assist)
# and with one shared junction actor.
if [ "${EXTRAS:-1}" = 1 ]; then
    train junctions_star --assist "$out/junctions_high.safetensors" --junctions-only
    train junctions_high_share --assist high --junctions-only --share
    evaluate junctions_star high
    evaluate junctions_high_share high
fi

# From scratch with large batches (ours): 16 episodes per update, returns
# discounted by elapsed time (120 s), advantage normalisation, lr 3e-4, and
# the same with the paper's per-decision returns, for contrast. Selection by
# sampled evaluation, since an argmax of a broad policy collapses the plant.
if [ "${EXTRAS:-1}" = 1 ]; then
    big=(--assist none --adv-norm --batch 16 --lr 3e-4 --eval-sample --eval-every 32 --episodes 1200)
    train scratch_big_time "${big[@]}" --time-horizon-s 120
    train scratch_big_decision "${big[@]}"
    evaluate scratch_big_time random
    evaluate scratch_big_decision random
fi

# Per-storage incoming actors (ours, --per-storage): the same large-batch
# recipe from scratch (2400 episodes), with High assisting (1200), and with
# High assisting plus a behaviour-cloning term on its decisions (600).
if [ "${EXTRAS:-1}" = 1 ]; then
    ps=(--per-storage --time-horizon-s 120 --adv-norm --batch 16 --lr 3e-4 --eval-sample --eval-every 32)
    train scratch_per_storage "${ps[@]}" --assist none --episodes 2400
    train high_per_storage "${ps[@]}" --assist high --episodes 1200
    train high_per_storage_imitation "${ps[@]}" --assist high --imitation 1.0 --episodes 600
    evaluate scratch_per_storage random
    evaluate high_per_storage high
    evaluate high_per_storage_imitation high
fi

# The paper plant's junctions: High at the incoming points and junction
# actors, with the paper's returns (the shipped policies/paper_marl.safetensors
# is junctions_stable): as the paper's learning rate, and stabilised with a
# lower one and gradient-norm clipping.
if [ "$paper" = 1 ]; then
    train junctions_high --assist high --junctions-only
    train junctions_stable --assist high --junctions-only --lr 3e-4 --max-grad-norm 0.5 \
        --batch 4 --episodes 600 --eval-every 20
    evaluate junctions_high high
    evaluate junctions_stable high
fi

# Transfer (beyond the paper): the per-storage shared actor trained on the
# paper plant, on three_loop and on the four-loop ring, against their tuned
# High: zero-shot, and after a 160-episode fine-tune there (PPO alone).
if [ "$paper" = 1 ]; then
    src="$out/ps_high_imitation.safetensors"
    for target in three_loop:layouts/three_loop.ron ring4:layouts/ring4.ron; do
        tname=${target%%:*}
        tlay=${target#*:}
        if [ -z "${SKIP_DONE:-}" ] || [ ! -f "$out/transfer_$tname.zero.json" ]; then
            "$bin" eval --layout "$tlay" --seeds 150 --quiet --other-layout --policies "high,$src" \
                --baseline high --json "$out/transfer_$tname.zero.json" >"$out/transfer_$tname.zero.txt"
            cat "$out/transfer_$tname.zero.txt" >&2
        fi
        if [ -z "${SKIP_DONE:-}" ] || [ ! -f "$out/transfer_$tname.tuned.train.log" ]; then
            "$bin" train --recipe paper --layout "$tlay" --init "$src" --other-layout --quiet \
                --per-storage --share --time-horizon-s 120 --adv-norm --batch 16 --lr 3e-4 \
                --max-grad-norm 0.5 --eval-sample --eval-every 32 --assist none --episodes 160 \
                --out "$out/transfer_$tname.tuned.safetensors" 2>&1 | tee "$out/transfer_$tname.tuned.train.log" >&2
        fi
        if [ -z "${SKIP_DONE:-}" ] || [ ! -f "$out/transfer_$tname.tuned.json" ]; then
            "$bin" eval --layout "$tlay" --seeds 150 --quiet --policies "high,$out/transfer_$tname.tuned.safetensors" \
                --baseline high --json "$out/transfer_$tname.tuned.json" >"$out/transfer_$tname.tuned.txt"
            cat "$out/transfer_$tname.tuned.txt" >&2
        fi
    done
fi

# The paper plant, more of our recipe: per-storage shared incoming actor and
# junction actors (hybrid), with imitation of High.
if [ "$paper" = 1 ]; then
    ps=(--per-storage --share --time-horizon-s 120 --adv-norm --batch 16 --eval-sample --eval-every 32)
    train ps_hybrid_imitation "${ps[@]}" --lr 3e-4 --hybrid --assist high --imitation 1.0 --episodes 600
    evaluate ps_hybrid_imitation high
fi

# Transfer, longer: ring4's half-hour episodes are cheap, so 1600 episodes
# (about 20 s) of fine-tuning from the paper checkpoint, against the same
# recipe from scratch on ring4.
if [ "$paper" = 1 ]; then
    r4=(--layout layouts/ring4.ron --per-storage --share --time-horizon-s 120 --adv-norm --batch 16 --lr 3e-4
        --max-grad-norm 0.5 --eval-sample --eval-every 32 --assist none --episodes 1600 --quiet)
    for run in transfer_ring4.long ring4_scratch; do
        if [ -n "${SKIP_DONE:-}" ] && [ -f "$out/$run.json" ]; then continue; fi
        init=()
        [ "$run" = transfer_ring4.long ] && init=(--init "$out/ps_high_imitation.safetensors" --other-layout)
        "$bin" train --recipe paper "${r4[@]}" "${init[@]}" --out "$out/$run.safetensors"
        "$bin" eval --layout layouts/ring4.ron --seeds 150 --quiet --policies "high,$out/$run.safetensors" \
            --baseline high --json "$out/$run.json" >&2
    done
fi
