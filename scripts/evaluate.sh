# Shared by scripts/marl_experiments.sh and scripts/mappo_paper.sh (sourced,
# not run): evaluates checkpoints and the heuristics on the 150 held-out
# seeds 0..149 into $out, with $bin on the plant of "${lay[@]}"; SKIP_DONE=1
# keeps evaluations already written.

# The heuristics, once: random, low, medium, high against high.
evaluate_heuristics() {
    if [ -z "${SKIP_DONE:-}" ] || [ ! -f "$out/heuristics.json" ]; then
        "$bin" eval "${lay[@]}" --seeds 150 --quiet --policies random,low,medium,high --baseline high \
            --json "$out/heuristics.json" | tee "$out/heuristics.txt" >&2
    fi
}

# evaluate NAME BASELINE MODE...: $out/NAME.safetensors paired against the
# heuristic BASELINE, once per MODE: na (as served), na-sampled (--sample),
# assisted (--assist: its training assistant interleaved); the per-episode
# CSV goes beside the JSON (scripts/mappo_claims.py pairs them by seed).
evaluate_modes() {
    local name=$1 base=$2
    shift 2
    for mode in "$@"; do
        if [ -n "${SKIP_DONE:-}" ] && [ -f "$out/$name.$mode.json" ]; then
            continue
        fi
        local extra=()
        [ "$mode" = assisted ] && extra=(--assist)
        [ "$mode" = na-sampled ] && extra=(--sample)
        "$bin" eval "${lay[@]}" --seeds 150 --quiet --policies "$base,$out/$name.safetensors" --baseline "$base" \
            --json "$out/$name.$mode.json" --csv "$out/$name.$mode.csv" "${extra[@]}" >"$out/$name.$mode.txt"
        echo "-- $name ($mode) vs $base" >&2
        cat "$out/$name.$mode.txt" >&2
    done
}
