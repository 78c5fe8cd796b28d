"""Speed of the Python environments (the figures in the README).

    python examples/benchmark.py            # three_loop, about 40 s
    python examples/benchmark.py --quick    # fewer repetitions

1. PettingZoo's own `performance_benchmark` on the AEC env (random legal
   actions drawn by PettingZoo from the action mask; 5 s).
2. A plain AEC loop (`last()` + `step()` with random actions).
3. The parallel env (random action for the agent with the event).
4. `VecEnv` steps/s (one step = one decision of one plant) for several batch
   sizes and thread counts, with random actions from `sample_actions`.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import time

import numpy as np
from pettingzoo.test import performance_benchmark

import mhs_des


def pz_benchmark(layout):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        performance_benchmark(mhs_des.env(layout=layout, seed=0))
    line = [l for l in buf.getvalue().splitlines() if "turns per second" in l][0]
    return float(line.split()[0])


def aec_loop(layout, turns):
    env = mhs_des.env(layout=layout, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    acts = rng.random(turns + 1)
    sizes = {a: env.action_space(a).n for a in env.possible_agents}
    t0 = time.perf_counter()
    for i in range(turns):
        agent = env.agent_selection
        obs, rew, term, trunc, info = env.last()
        if term or trunc:
            env.step(None)
            if not env.agents:
                env.reset()
            continue
        env.step(int(acts[i] * sizes[agent]))
    return turns / (time.perf_counter() - t0)


def parallel_loop(layout, steps):
    env = mhs_des.parallel_env(layout=layout, seed=0)
    obs, infos = env.reset()
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()
        sel = next(a for a in env.agents if infos[a]["event"])
        obs, rew, term, trunc, infos = env.step({sel: int(rng.integers(env.action_space(sel).n))})
    return steps / (time.perf_counter() - t0)


def vec_loop(layout, n, threads, steps):
    v = mhs_des.VecEnv(n, layout=layout, seed=0, threads=threads)
    obs, _ = v.reset()
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, rew, term, trunc, info = v.step(v.sample_actions(obs, rng))
    return n * steps / (time.perf_counter() - t0), v.threads


def rust_hour(layout, reps):
    t0 = time.perf_counter()
    ks = mhs_des.evaluate(layout, reps, "random", "random", threads=1)
    dt = (time.perf_counter() - t0) / reps
    turns = sum(sum(k["decisions"]) for k in ks) / reps
    return dt, turns


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layout", default="three_loop")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    k = 1 if args.quick else 3
    print(f"layout {args.layout}")
    dt, turns = rust_hour(args.layout, 10 * k)
    print(f"Rust only (random + junction coin flip, 1 thread): {dt * 1e3:.1f} ms per episode, "
          f"{turns:.0f} decisions -> {turns / dt / 1e3:.0f} k decisions/s")
    print(f"PettingZoo performance_benchmark (AEC): {pz_benchmark(args.layout) / 1e3:.0f} k turns/s")
    best = max(aec_loop(args.layout, 100_000) for _ in range(k))
    print(f"AEC loop, last() + step(random): {best / 1e3:.0f} k turns/s")
    best = max(parallel_loop(args.layout, 30_000) for _ in range(k))
    print(f"parallel env, random action for the agent with the event: {best / 1e3:.0f} k steps/s")
    for n in (1, 16, 64, 256):
        for threads in (1, 2):
            if n == 1 and threads == 2:
                continue
            steps = max(200, 200_000 // n)
            best, th = max(vec_loop(args.layout, n, threads, steps) for _ in range(k))
            print(f"VecEnv n={n:>3} threads={th}: {best / 1e3:.0f} k plant steps/s")


if __name__ == "__main__":
    main()
