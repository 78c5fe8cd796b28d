"""What-if grid with Ray Tune: pallets x connector cap, each trial running the
Rust evaluator (`mhs_des.evaluate`: whole episodes under a heuristic, in
Rust, on the trial's own seeds).

Local (starts a Ray instance on this machine):

    python examples/tune_sweep.py --pallets 400,450,500,550 --caps 4,6,8 --seeds 30

Small and quick (what CI runs):

    python examples/tune_sweep.py --layout mini --pallets 60,80 --caps 2,4 --seeds 3

On a cluster: start Ray on the nodes (``ray start --head`` on one,
``ray start --address=HEAD:6379`` on the others), install the ``mhs_des``
wheel on every node (``pip install mhs_des-*.whl``; or pass
``--runtime-env-pip /shared/path/mhs_des-....whl`` to have Ray install it),
then run this script on the head node with ``--address auto`` (or set
``RAY_ADDRESS``). Each trial takes ``--cpus-per-trial`` CPUs and gives the
Rust evaluator as many threads; Tune spreads trials over the cluster.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import ray
from ray import tune

import mhs_des


def trial(config):
    """One grid point: episodes on the trial's seeds, KPIs reported to Tune."""
    overrides = {"pallets": int(config["pallets"]), "connector.cap": int(config["cap"])}
    t0 = time.perf_counter()
    ks = mhs_des.evaluate(
        layout=config["layout"],
        seeds=range(config["seed_base"], config["seed_base"] + config["seeds"]),
        incoming=config["incoming"],
        junction=config["junction"],
        hours=config["hours"],
        overrides=overrides,
        threads=config["threads"],
    )
    tps = [k["throughput"] for k in ks]
    tune.report(
        {
            "throughput_mean": statistics.fmean(tps),
            "throughput_median": statistics.median(tps),
            "throughput_min": min(tps),
            "overrides_mean": statistics.fmean(k["overrides"] for k in ks),
            "gridlocks": sum(k["gridlock"] is not None for k in ks),
            "episodes": len(ks),
            "eval_s": time.perf_counter() - t0,
        }
    )


def ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layout", default="three_loop", help="three_loop, tiny, mini or a .ron file")
    ap.add_argument("--pallets", type=ints, default=[400, 450, 500, 550])
    ap.add_argument("--caps", type=ints, default=[4, 6, 8], help="cap of every connector")
    ap.add_argument("--seeds", type=int, default=30, help="episodes per grid point")
    ap.add_argument("--seed-base", type=int, default=0)
    ap.add_argument("--hours", type=float, default=None)
    ap.add_argument("--incoming", default="high")
    ap.add_argument("--junction", default="rule")
    ap.add_argument("--cpus-per-trial", type=int, default=1)
    ap.add_argument("--address", default=os.environ.get("RAY_ADDRESS"), help="Ray cluster (auto, HOST:PORT); default: a local instance")
    ap.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local instance (default: all)")
    ap.add_argument("--runtime-env-pip", default=None, help="a wheel or requirement Ray installs on every worker")
    ap.add_argument("--storage", default=None, help="where Tune writes results (default: a temporary folder)")
    args = ap.parse_args(argv)

    layout = mhs_des._env._resolve_layout(args.layout)
    # Fail fast on a bad layout or grid before starting Ray.
    for p in args.pallets:
        for c in args.caps:
            mhs_des.load_plant(layout, args.hours, {"pallets": p, "connector.cap": c})

    runtime_env = {"pip": [args.runtime_env_pip]} if args.runtime_env_pip else None
    if args.address:
        ray.init(address=args.address, runtime_env=runtime_env)
    else:
        ray.init(num_cpus=args.num_cpus, runtime_env=runtime_env, include_dashboard=False)

    param_space = {
        "pallets": tune.grid_search(args.pallets),
        "cap": tune.grid_search(args.caps),
        "layout": layout,
        "seeds": args.seeds,
        "seed_base": args.seed_base,
        "hours": args.hours,
        "incoming": args.incoming,
        "junction": args.junction,
        "threads": args.cpus_per_trial,
    }
    storage = args.storage or tempfile.mkdtemp(prefix="mhs_tune_")
    t0 = time.perf_counter()
    tuner = tune.Tuner(
        tune.with_resources(trial, {"cpu": args.cpus_per_trial}),
        param_space=param_space,
        tune_config=tune.TuneConfig(metric="throughput_mean", mode="max"),
        run_config=tune.RunConfig(name="mhs_whatif", storage_path=storage, verbose=0),
    )
    grid = tuner.fit()
    wall = time.perf_counter() - t0
    errors = [r.error for r in grid if r.error]
    if errors:
        raise SystemExit(f"{len(errors)} trial(s) failed: {errors[0]}")

    rows = sorted(
        (r.config["pallets"], r.config["cap"], r.metrics) for r in grid
    )
    print(f"what-if grid on {os.path.basename(layout)}: {len(rows)} trials x {args.seeds} seeds, "
          f"{args.incoming} + {args.junction}, {wall:.1f} s wall")
    print(f"{'pallets':>8} {'cap':>4} {'mean':>9} {'median':>8} {'min':>6} {'overrides':>9} {'gridlocks':>9}")
    for p, c, m in rows:
        print(f"{p:>8} {c:>4} {m['throughput_mean']:>9.1f} {m['throughput_median']:>8.1f} "
              f"{m['throughput_min']:>6} {m['overrides_mean']:>9.1f} {m['gridlocks']:>9}")
    best = grid.get_best_result()
    print(f"best: pallets {best.config['pallets']}, cap {best.config['cap']}: "
          f"mean throughput {best.metrics['throughput_mean']:.1f}")
    ray.shutdown()
    return rows


if __name__ == "__main__":
    main()
