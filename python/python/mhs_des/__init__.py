"""mhs_des: PettingZoo environments over the mhs-des conveyor
material-handling simulator, which runs in Rust.

- `env` (AEC) and `parallel_env` (the paper's all-agents-every-step shape),
- `VecEnv`: many plants stepped per call inside Rust,
- `with_state`: the global state in every observation (for RLlib),
- `policies`: the paper's heuristics, deciding exactly as ``mhs-des run``,
- `evaluate` / `run_episode`: whole episodes in Rust (for sweeps),
- `train`: ``mhs-des train`` with its episodes on a Ray cluster.
"""

from __future__ import annotations

import json
import os
from typing import Any, Iterable

from . import _core, _resume, policies
from ._core import REWARD_SCALE, PlantHandle
from ._env import (
    INCOMING_FEATURES,
    JUNCTION_FEATURES,
    OBSERVATIONS,
    MhsAecEnv,
    MhsParallelEnv,
    load_plant,
    packaged_layouts,
)
from ._train import flag_words, train
from .vector import VecEnv
from .wrappers import StateInObservation, with_state

__version__ = _core.__version__


def env(
    layout="three_loop",
    seed: int | None = None,
    hours: float | None = None,
    overrides: dict[str, Any] | None = None,
    render_mode: str | None = None,
    observation: str = "paper",
) -> MhsAecEnv:
    """The AEC environment (`pettingzoo.AECEnv`).

    Agents ``incoming_0..`` (one per incoming point; ``Discrete(n_storages)``:
    the storage for the pallet just loaded) and ``junction_0..`` (one per
    junction; ``Discrete(2)``: 0 stay, 1 cross for the empty pallet just
    served). ``agent_selection`` is the decision point whose event has just
    fired; one agent may get several turns in a row. Observations are
    ``{"observation": float32[obs_len] (45 on three_loop), "action_mask":
    int8[n]}``; the selected agent's mask is all ones. Rewards: docs/semantics.md
    (module `mhs_des._env`). The horizon truncates every agent (a gridlock
    terminates them). ``render()`` gives a text summary (``render_mode``
    ``"human"`` prints it, ``"ansi"`` returns it).

    ``observation`` picks what ``"observation"`` holds (docs/python.md):
    ``"paper"`` the paper's vector above, the same length for every agent;
    ``"features"`` what the rule-shaped and MAPPO actors read, an incoming
    agent's 6 numbers per storage flattened (``INCOMING_FEATURES``; storage
    ``k`` at ``6k..6k+6``, zeros for one it cannot reach: 120 numbers on
    three_loop) and a junction's 4 (``JUNCTION_FEATURES``), so the classes
    differ in size. ``state()`` / ``state_space`` is the global state for a
    centralised critic: with ``"paper"`` the observation without the agent
    id, with ``"features"`` the MAPPO critic's (that, pallets per loop, time
    elapsed, who decides). Another word is a ``ValueError`` naming the
    choices.

    ``layout``, ``hours`` and ``overrides`` are as for `load_plant`. ``seed``
    starts the seed sequence: ``reset()`` without a seed plays the next one.
    """
    return MhsAecEnv(
        layout=layout, seed=seed, hours=hours, overrides=overrides, render_mode=render_mode, observation=observation
    )


def raw_env(**kwargs) -> MhsAecEnv:
    """Same as `env` (PettingZoo naming)."""
    return env(**kwargs)


def parallel_env(
    layout="three_loop",
    seed: int | None = None,
    hours: float | None = None,
    overrides: dict[str, Any] | None = None,
    render_mode: str | None = None,
    observation: str = "paper",
) -> MhsParallelEnv:
    """The parallel environment (`pettingzoo.ParallelEnv`), the paper's shape:
    every step lists all agents, and exactly one of them has an event (the
    next decision). Convention: the agent with the event has an all-ones
    ``action_mask`` and ``infos[agent]["event"] == True``; every other agent
    has an all-zeros ("all-skip") mask and ``"event": False``, and its action
    is ignored (it may be anything, or absent). ``rewards[agent]`` is
    ``0.01 *`` the throughput completed during the step for every agent that
    has decided before, so summing an agent's rewards between two of its
    events gives docs/semantics.md's reward. Arguments (``observation``
    included) as for `env`."""
    return MhsParallelEnv(
        layout=layout, seed=seed, hours=hours, overrides=overrides, render_mode=render_mode, observation=observation
    )


def run_episode(
    layout="three_loop",
    seed: int = 0,
    incoming: str = "high",
    junction: str = "rule",
    hours: float | None = None,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One whole episode in Rust under heuristics (words as for
    ``mhs-des run --policy/--junction``); returns its KPIs."""
    plant = load_plant(layout, hours, overrides)
    return json.loads(_core.run_episode(plant, int(seed), incoming, junction))


def _seed_list(seeds) -> list[int]:
    """``seeds`` as a list: an int ``k`` is ``0..k-1`` (``k`` at least 1),
    an iterable its whole numbers, each in ``0..2**64``."""
    if isinstance(seeds, bool):
        raise TypeError("seeds: a number of seeds or a list of seeds, not a bool")
    if isinstance(seeds, int):
        if seeds < 1:
            raise ValueError(
                f"seeds={seeds}: a number of seeds must be at least 1 (or pass a list of seeds)"
            )
        return list(range(seeds))
    out = []
    for s in seeds:
        if isinstance(s, float) and not s.is_integer():
            raise ValueError(f"seeds: {s} is not a whole number")
        v = int(s)
        if not 0 <= v < 2**64:
            raise ValueError(f"seeds: {v} is outside 0..2**64 (seeds are unsigned 64-bit)")
        out.append(v)
    if not out:
        raise ValueError("seeds: the list is empty")
    return out


def evaluate(
    layout="three_loop",
    seeds: Iterable[int] | int = 10,
    incoming: str = "high",
    junction: str = "rule",
    hours: float | None = None,
    overrides: dict[str, Any] | None = None,
    threads: int | None = None,
    log: str | None = None,
    resume: bool = False,
) -> list[dict[str, Any]]:
    """Episodes on many seeds (an int ``k`` means seeds ``0..k-1``) in
    parallel on Rust threads, GIL released; KPIs per seed, in seed order.

    With ``log`` (a path), finished episodes are appended to that progress
    log (JSON lines, the command line's format) as they come, in batches of
    a few per thread; ``resume=True`` takes the episodes already there as
    done and runs only the rest, returning exactly what an uninterrupted
    call returns. A log written with other arguments is refused with a
    ``ValueError`` naming the argument. A killed call loses at most the batch
    that was running."""
    seeds = _seed_list(seeds)
    if threads is not None and int(threads) < 1:
        raise ValueError(f"threads must be at least 1 (None: all cores), got {threads}")
    plant = load_plant(layout, hours, overrides)
    if log is None:
        if resume:
            raise ValueError("resume=True needs the progress log: pass log=PATH")
        return [json.loads(k) for k in _core.evaluate(plant, seeds, incoming, junction, threads)]
    settings = {
        "layout": str(layout),
        "hours": hours,
        "overrides": overrides,
        "incoming": incoming,
        "junction": junction,
        "seeds": seeds,
    }
    journal = _resume.ProgressLog(log, "python.evaluate", settings, resume)
    try:
        todo = [s for s in seeds if str(s) not in journal.done]
        batch = 4 * (threads or os.cpu_count() or 1)
        for i in range(0, len(todo), batch):
            part = todo[i : i + batch]
            for s, k in zip(part, _core.evaluate(plant, part, incoming, junction, threads)):
                journal.done[str(s)] = json.loads(k)
                journal.append(str(s), journal.done[str(s)])
    finally:
        journal.close()
    return [journal.done[str(s)] for s in seeds]


__all__ = [
    "env",
    "raw_env",
    "parallel_env",
    "VecEnv",
    "with_state",
    "StateInObservation",
    "MhsAecEnv",
    "MhsParallelEnv",
    "PlantHandle",
    "load_plant",
    "packaged_layouts",
    "policies",
    "run_episode",
    "evaluate",
    "train",
    "flag_words",
    "REWARD_SCALE",
    "OBSERVATIONS",
    "INCOMING_FEATURES",
    "JUNCTION_FEATURES",
]
