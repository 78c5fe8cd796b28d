"""Speed of the Python environments (the figures in docs/performance.md).

    python examples/benchmark.py            # three_loop, about 40 s
    python examples/benchmark.py --quick    # fewer repetitions

1. PettingZoo's own `performance_benchmark` on the AEC env (random legal
   actions drawn by PettingZoo from the action mask; 5 s).
2. A plain AEC loop (`last()` + `step()` with random actions).
3. The parallel env (random action for the agent with the event).
4. `VecEnv` steps/s (one step = one decision of one plant) for several batch
   sizes and thread counts, with random actions from `sample_actions`.

    python examples/benchmark.py --pairs 8  # 2 threads / 1 thread, paired

With `--pairs N` it measures only the VecEnv's thread gain: N interleaved
1-thread / 2-thread runs per batch size, each started after 0.3 s of at
least 90 % idle CPU (Linux: /proc/stat), and prints the per-pair ratios'
median and range (one thread's speed drifts with whatever else runs, so
single figures mislead).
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


def _cpu_times():
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return v[3] + v[4], sum(v)


def wait_idle(max_wait=20.0):
    """Waits (at most `max_wait` s) for 0.3 s of >= 90 % idle CPU."""
    t_end = time.time() + max_wait
    while time.time() < t_end:
        i0, s0 = _cpu_times()
        time.sleep(0.3)
        i1, s1 = _cpu_times()
        if s1 > s0 and (i1 - i0) / (s1 - s0) >= 0.9:
            return True
    return False


def thread_pairs(layout, pairs):
    for n in (16, 64, 256):
        ones, twos = [], []
        steps = max(200, 100_000 // n)
        for _ in range(pairs):
            wait_idle()
            ones.append(vec_loop(layout, n, 1, steps)[0])
            wait_idle()
            twos.append(vec_loop(layout, n, 2, steps)[0])
        r = sorted(b / a for a, b in zip(ones, twos))
        print(f"VecEnv n={n:>3}: 1 thread {min(ones) / 1e3:.0f}-{max(ones) / 1e3:.0f} k, "
              f"2 threads {min(twos) / 1e3:.0f}-{max(twos) / 1e3:.0f} k plant steps/s; "
              f"2 / 1 per pair: median {r[len(r) // 2]:.2f} (range {r[0]:.2f}-{r[-1]:.2f})", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layout", default="three_loop")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--pairs", type=int, default=0, help="only the VecEnv thread gain, N interleaved pairs per n")
    args = ap.parse_args(argv)
    if args.pairs > 0:
        print(f"layout {args.layout}")
        thread_pairs(args.layout, args.pairs)
        return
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
