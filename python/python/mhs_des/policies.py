"""The paper's heuristics (and anything ``mhs-des run --policy`` accepts) as
callables that decide for an environment's pending agent, in Rust, with the
episode's own policy random stream, exactly as the CLI does.

    import mhs_des
    from mhs_des import policies

    env = mhs_des.env(seed=3)
    policy = policies.pair(policies.high(), policies.rule())
    env.reset()
    for agent in env.agent_iter():
        env.step(policy(env))       # None once the agent is done
    print(env.throughput)           # == `mhs-des run --seed 3 --policy high --junction rule`

Incoming-only policies (``high``, ``medium``, ``low``) and junction-only ones
(``rule``) raise ValueError when asked for the other class; ``random``
decides for both (a coin flip at junctions); `pair` combines two.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from . import _core


class Policy:
    """A dispatching policy. Call it with an environment (AEC or parallel)
    to get the action of the agent whose decision is pending (None once the
    episode is over); `batch` does the same for every plant of a `VecEnv`."""

    def __init__(self, inner: _core.Policy):
        self._inner = inner

    @property
    def name(self) -> str:
        return self._inner.name

    @property
    def decides_incoming(self) -> bool:
        return self._inner.decides_incoming

    @property
    def decides_junction(self) -> bool:
        return self._inner.decides_junction

    def __call__(self, env) -> int | None:
        core = getattr(getattr(env, "unwrapped", env), "_core", None)
        if not isinstance(core, _core.AecCore):
            raise TypeError("expected an mhs_des environment (mhs_des.env() or mhs_des.parallel_env())")
        return self._inner.decide(core)

    def parallel_actions(self, env) -> dict[str, int]:
        """Actions for a parallel env's step: the pending agent's decision,
        0 for every other agent (ignored by the env)."""
        a = self(env)
        sel = env.unwrapped._core.selected
        return {
            name: (a if i == sel else 0) for i, name in enumerate(env.possible_agents)
        }

    def batch(self, venv) -> np.ndarray:
        """int64 actions for the pending decision of every plant of a VecEnv."""
        return self._inner.decide_batch(venv._core)

    def __repr__(self) -> str:
        return f"mhs_des.policies.Policy({self.name!r})"


def parse(word: str) -> Policy:
    """Any word ``mhs-des run --policy/--junction`` accepts: ``random``,
    ``low``, ``medium``, ``high``, ``rule``, ``junction-random``, a
    ``policies/*.ron`` file, ``marl`` or a ``*.safetensors`` checkpoint."""
    return Policy(_core.Policy.parse(word))


def _constants(word: str) -> dict[str, float]:
    spec = json.loads(_core.Policy.parse(word).constants() or "{}")
    return next(iter(spec.values())) if isinstance(spec, dict) and spec else {}


def _tuned(word: str, make, **given: float | None) -> Policy:
    """The heuristic `word` with the constants `given`, three_loop's where a
    constant is None; with none given, the plant's own tuned `word`."""
    if all(v is None for v in given.values()):
        return parse(word)
    d = _constants(word)
    return Policy(make(*(float(d[k] if v is None else v) for k, v in given.items())))


def high(c1: float | None = None, c2: float | None = None, c3: float | None = None) -> Policy:
    """High (incoming agents), with the tuned constants of the plant it runs
    on (found from its layout file as ``mhs-des run`` finds them) unless
    given; a constant left out is three_loop's."""
    return _tuned("high", _core.Policy.high, c1=c1, c2=c2, c3=c3)


def medium(c1: float | None = None, c_l: float | None = None) -> Policy:
    """Medium (incoming agents), with the tuned constants of the plant it
    runs on (found from its layout file as ``mhs-des run`` finds them)
    unless given; a constant left out is three_loop's."""
    return _tuned("medium", _core.Policy.medium, c1=c1, c_l=c_l)


def low() -> Policy:
    """Low: uniform over the incoming point's own loop."""
    return parse("low")


def random() -> Policy:
    """Random: uniform over all storages; a coin flip at junctions."""
    return parse("random")


def rule() -> Policy:
    """The junction rule: send an empty toward the loop that holds fewer
    pallets (ties stay)."""
    return parse("rule")


def junction_random() -> Policy:
    """A coin flip at junctions."""
    return parse("junction-random")


def pair(incoming: Policy | str, junction: Policy | str = "rule") -> Policy:
    """Incoming decisions from ``incoming``, junction decisions from
    ``junction`` (policies or words)."""
    inc = parse(incoming) if isinstance(incoming, str) else incoming
    jun = parse(junction) if isinstance(junction, str) else junction
    return Policy(_core.Policy.pair(inc._inner, jun._inner))


__all__: list[Any] = [
    "Policy",
    "parse",
    "high",
    "medium",
    "low",
    "random",
    "rule",
    "junction_random",
    "pair",
]
