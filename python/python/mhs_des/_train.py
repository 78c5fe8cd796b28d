"""`train`: ``mhs-des train`` with its episodes run on a Ray cluster.

The recipe is the Rust one, unchanged: it runs on a thread of the calling
process and asks for episodes batch by batch (``Training.ask``); each batch
is cut into tasks (one dispatcher on a few seeds of one plant), run as Ray
tasks by ``run_task`` on any node, and told back (``Training.tell``). An
episode is a pure function of its plant, dispatcher and seed, so the
checkpoint is the same bytes as ``mhs-des train`` with the same flags writes
on one machine. A task whose worker dies is run again; a task that keeps
failing stops the run with an error and no checkpoint (the progress log
stays, so ``resume=True`` continues it).
"""

from __future__ import annotations

import json
import os
from typing import Any, Iterable

from . import _core
from ._env import _BUILTIN, _resolve_layout


def _run_task(layout_json: str, task_json: str) -> list[int]:
    """What a Ray worker runs: one task's throughputs (the wheel must be
    installed on every node)."""
    from mhs_des import _core as core

    return core.run_task(layout_json, task_json)


def flag_words(flags: dict[str, Any]) -> list[str]:
    """``{"warm_iters": 2, "quiet": True, "family": ["a", "b"]}`` as the
    CLI's words: ``--warm-iters 2 --quiet --family a,b`` (what `train`
    passes, for running the same training with ``mhs-des train``);
    ``False`` and ``None`` leave a flag out."""
    words: list[str] = []
    for key, value in flags.items():
        flag = "--" + key.replace("_", "-")
        if value is None or value is False:
            continue
        if value is True:
            words.append(flag)
        elif isinstance(value, (list, tuple)):
            words += [flag, ",".join(os.fspath(v) if isinstance(v, os.PathLike) else str(v) for v in value)]
        else:
            words += [flag, os.fspath(value) if isinstance(value, os.PathLike) else str(value)]
    return words


def _target_words(layout_or_family) -> list[str]:
    """A layout (a file, a packaged name, ``"three_loop"``) as ``--layout``;
    a folder, a comma-separated string or a list as ``--family``."""
    if isinstance(layout_or_family, (list, tuple)):
        return ["--family", ",".join(_resolve_layout(p) for p in layout_or_family)]
    name = os.fspath(layout_or_family)
    if "," in name or os.path.isdir(name):
        return ["--family", ",".join(_resolve_layout(p.strip()) for p in name.split(","))]
    if name == "three_loop":
        return []  # the CLI's embedded default
    if name in _BUILTIN:
        raise ValueError(f"{name!r} is built in without a file; train on a .ron layout (layouts/{name}.ron)")
    return ["--layout", _resolve_layout(name)]


def _gather(ray, task_fn, plant_refs: dict, tasks: list, max_retries: int) -> list[list[int]]:
    """Every task's throughputs, in order; a task that fails (its worker
    died, its node went away) is submitted again, up to ``max_retries``
    times."""
    running = {}
    for i, (plant, task) in enumerate(tasks):
        running[task_fn.remote(plant_refs[plant], task)] = i
    attempts = [0] * len(tasks)
    results: list = [None] * len(tasks)
    try:
        while running:
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                i = running.pop(ref)
                try:
                    results[i] = ray.get(ref)
                except ray.exceptions.RayError as e:
                    attempts[i] += 1
                    if attempts[i] > max_retries:
                        raise RuntimeError(f"an episode task failed {attempts[i]} times; the last error: {e}") from e
                    plant, task = tasks[i]
                    running[task_fn.remote(plant_refs[plant], task)] = i
    finally:
        for ref in running:  # a failed or interrupted batch: the rest is not needed
            ray.cancel(ref)
    return results


def train(
    layout_or_family="three_loop",
    out: str | os.PathLike | None = None,
    ray_address: str | None = None,
    *,
    num_cpus: int | None = None,
    seeds_per_task: int = 8,
    max_retries: int = 3,
    task=None,
    **flags: Any,
) -> dict:
    """Runs ``mhs-des train`` with its episodes on a Ray cluster and returns
    its summary (``out``, ``episodes``, ``selected``, ``selection_means``,
    ``held_out``: the comparisons the CLI prints).

    ``layout_or_family``: a layout file or packaged name (``--layout``), or a
    folder, a comma-separated string or a list of layouts (``--family``).
    ``out`` is ``--out``. ``flags`` are the CLI's flags of ``train`` with
    underscores (``warm_iters=10``, ``train_seeds=16``, ``resume=True``,
    ``init="general"``); the CLI's parser checks them, so a misspelt one is
    an error naming it. Only the search recipe (the default) runs on Ray.

    ``ray_address``: ``None`` joins the cluster of ``RAY_ADDRESS`` or starts
    a local Ray instance (``num_cpus`` CPUs); ``"auto"`` or ``"HOST:PORT"``
    joins a running cluster. A Ray session already open in this process is
    used as it is. ``seeds_per_task`` cuts each batch into tasks (smaller:
    more, shorter tasks). ``task``: a Ray remote function ``(layout_json,
    task_json) -> list[int]`` to run the tasks instead of the default
    (``run_task`` on one CPU), for other resources or placement.
    """
    import ray

    if seeds_per_task < 1:
        raise ValueError(f"seeds_per_task must be at least 1, got {seeds_per_task}")
    if max_retries < 0:
        raise ValueError(f"max_retries must be at least 0, got {max_retries}")
    words = _target_words(layout_or_family)
    if out is not None:
        words += ["--out", os.fspath(out)]
    words += flag_words(flags)
    training = _core.Training(words, seeds_per_task)
    started = not ray.is_initialized()
    if started:
        ray.init(address=ray_address, num_cpus=num_cpus, include_dashboard=False, logging_level="WARNING")
    task_fn = task if task is not None else ray.remote(num_cpus=1, max_retries=0)(_run_task)
    plant_refs: dict = {}
    try:
        while (batch := training.ask()) is not None:
            plants, tasks = batch
            for number, layout_json in plants:
                plant_refs[number] = ray.put(layout_json)
            training.tell(_gather(ray, task_fn, plant_refs, tasks, max_retries))
    except BaseException as e:
        training.abort(f"{type(e).__name__}: {e}")
        try:
            training.finish()
        except RuntimeError:
            pass  # the recipe stopped because of `e`
        raise
    finally:
        if started:
            ray.shutdown()
    return json.loads(training.finish())


__all__: Iterable[str] = ["train", "flag_words"]
