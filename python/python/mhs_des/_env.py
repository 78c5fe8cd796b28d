"""PettingZoo environments over the Rust engine.

`MhsAecEnv` (``mhs_des.env()``) is the agent-environment-cycle form: the
selected agent is the decision point whose event has just fired; the same
agent may get several turns in a row. `MhsParallelEnv`
(``mhs_des.parallel_env()``) is the paper's form: every step lists all
agents, exactly one of which has an event.

Rewards follow docs/semantics.md: an agent's reward for a decision is the plant
throughput completed between that decision and its next one (the last one:
until the episode ends), times 0.01. In PettingZoo terms every agent that has
decided at least once gets ``0.01 * (throughput completed during the step)``
at every step, so the cumulative reward an agent sees at its next turn is
exactly that sum. An agent's first turn carries reward 0.

Observations (``observation=``, docs/python.md): ``"paper"`` (the default)
is the paper's vector, ``obs_len`` numbers in [0, 1] for every agent, and
``state()`` is that vector without the agent id; ``"features"`` is what the
rule-shaped actors and the MAPPO recipe's actors read (an incoming agent:
6 numbers per storage, flattened; a junction: 4), and ``state()`` the MAPPO
critic's global state (the paper's vector without the id, pallets per
loop / 100, the time elapsed / the horizon, who decides, one-hot).
"""

from __future__ import annotations

import json
import os
import secrets
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv

from . import _core

_LAYOUT_DIR = os.path.join(os.path.dirname(__file__), "layouts")
_BUILTIN = ("three_loop", "tiny")

#: The words ``observation=`` takes.
OBSERVATIONS = ("paper", "features")

#: Numbers per storage in an incoming agent's ``"features"`` observation.
INCOMING_FEATURES = ("in", "out", "travel_10s", "loop_in", "other_loop", "loop_pallets_100")
#: Numbers in a junction's ``"features"`` observation.
JUNCTION_FEATURES = ("own_minus_other", "demand_other_minus_own", "x_other", "x_own")


def observation_boxes(plant, observation: str, obs_lens, state_len: int):
    """The observation ``Box`` of each agent and the state's ``Box`` for the
    option ``observation`` (``obs_lens``: each agent's length)."""
    if observation == "paper":
        boxes = [spaces.Box(0.0, 1.0, (n,), np.float32) for n in obs_lens]
        return boxes, spaces.Box(0.0, 1.0, (state_len,), np.float32)
    # Incoming rows are counts, times and flags (never negative); a
    # junction's are differences. The state: the paper's vector, pallets per
    # loop / 100 (at most all pallets), time and one-hots in [0, 1].
    n_in = plant.n_incoming
    boxes = [
        spaces.Box(0.0 if a < n_in else -np.inf, np.inf, (n,), np.float32) for a, n in enumerate(obs_lens)
    ]
    high = np.ones(state_len, np.float32)
    high[plant.obs_len - 1 : plant.obs_len - 1 + plant.n_loops] = max(1.0, plant.pallets / 100.0)
    return boxes, spaces.Box(np.zeros(state_len, np.float32), high, dtype=np.float32)


def packaged_layouts() -> list[str]:
    """Names of the layouts shipped with the package (besides the built-in
    ``three_loop`` and ``tiny``)."""
    if not os.path.isdir(_LAYOUT_DIR):
        return []
    return sorted(f[:-4] for f in os.listdir(_LAYOUT_DIR) if f.endswith(".ron"))


def _resolve_layout(layout: str | os.PathLike) -> str:
    name = os.fspath(layout)
    if name in _BUILTIN or os.path.exists(name):
        return name
    packaged = os.path.join(_LAYOUT_DIR, name + ".ron")
    if os.path.exists(packaged):
        return packaged
    return name  # Rust reports the unknown name


def load_plant(
    layout: str | os.PathLike | _core.PlantHandle = "three_loop",
    hours: float | None = None,
    overrides: dict[str, Any] | None = None,
) -> _core.PlantHandle:
    """Compiles a plant.

    ``layout`` is ``"three_loop"`` (the paper's plant), ``"tiny"``, a
    packaged layout name (see `packaged_layouts`), a ``.ron`` file, or an
    already compiled `PlantHandle`. ``hours`` replaces the episode length.
    ``overrides`` maps layout field paths to values, e.g.
    ``{"pallets": 400, "connector.cap": 4, "connector[J12].cap": 2,
    "node[S1].buffer": 10, "orders.per_hour": 2000.0}``.
    """
    if isinstance(layout, _core.PlantHandle):
        if hours is not None or overrides:
            raise ValueError("hours/overrides cannot be applied to a compiled PlantHandle")
        return layout
    name = _resolve_layout(layout)
    # A packaged layout taken by name takes the built-in tuned constants:
    # nothing is looked for inside the package.
    packaged = name != os.fspath(layout)
    return _core.load_plant(name, hours, overrides, packaged)


class _Seeds:
    """``reset(seed=s)`` plays ``s``; a later ``reset()`` without a seed plays
    ``s + 1``, ``s + 2``, ... The constructor's seed (or, without one, a
    random one) starts the sequence."""

    def __init__(self, seed: int | None):
        self._next = seed

    def take(self, seed: int | None) -> int:
        if seed is None:
            seed = self._next if self._next is not None else secrets.randbits(63)
        seed = int(seed)
        if not 0 <= seed < 2**64:
            raise ValueError(f"seed must be in 0..2**64-1, got {seed}")
        self._next = (seed + 1) % 2**64
        return seed


class _Common:
    """What both environments share: plant, spaces, seeds, rendering."""

    metadata: dict[str, Any]

    def _setup(self, layout, seed, hours, overrides, render_mode, observation):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.plant = load_plant(layout, hours, overrides)
        self._seeds = _Seeds(seed)
        self._core = _core.AecCore(self.plant, 0, observation)
        #: What the agents observe: ``"paper"`` or ``"features"``.
        self.observation_kind = self._core.observation
        self.possible_agents = list(self._core.agent_names)
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        boxes, state_box = observation_boxes(
            self.plant, self.observation_kind, self._core.obs_lens, self._core.state_len
        )
        self.observation_spaces = {
            a: spaces.Dict(
                {
                    "observation": box,
                    "action_mask": spaces.Box(0, 1, (n,), np.int8),
                }
            )
            for a, n, box in zip(self.possible_agents, self.plant.n_actions, boxes)
        }
        self.action_spaces = {
            a: spaces.Discrete(n) for a, n in zip(self.possible_agents, self.plant.n_actions)
        }
        #: Global state for a centralised critic (see `state`).
        self.state_space = state_box
        self.agents = []

    def observation_space(self, agent):
        """The agent's observation space (the same object on every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent):
        """The agent's action space (the same object on every call):
        ``Discrete(n_storages)`` for incoming agents, ``Discrete(2)`` (0 stay,
        1 cross) for junction agents."""
        return self.action_spaces[agent]

    def agent_class(self, agent: str) -> str:
        """``"incoming"`` or ``"junction"``."""
        return agent.split("_", 1)[0]

    def agent_node(self, agent: str) -> str:
        """The plant node of an agent (``I1``, ``J12``, ...)."""
        return self.plant.agent_nodes[self._index[agent]]

    def state(self) -> np.ndarray:
        """The global state for a centralised critic (float32,
        ``state_space.shape``): with ``observation="paper"`` the observation
        without the agent id (``obs_len - 1`` numbers in [0, 1]); with
        ``"features"`` the MAPPO critic's state: that, the pallets on each
        loop / 100, the time elapsed / the horizon, and who decides (class
        incoming, junction; then the agent), one-hot, all zero once the
        episode is over."""
        return self._core.state()

    @property
    def throughput(self) -> int:
        """Completions so far in this episode."""
        return self._core.throughput

    @property
    def tick(self) -> int:
        """Current time in ticks of 0.1 s."""
        return self._core.tick

    def kpis(self) -> dict[str, Any]:
        """The episode's KPIs (as ``mhs-des run --json`` prints them)."""
        return json.loads(self._core.kpis_json())

    def render(self):
        """A text summary: time, throughput, whose turn, pallets per loop,
        connector loads, In/Out per storage. Printed in ``"human"`` mode,
        returned in ``"ansi"`` mode."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode (use 'human' or 'ansi')")
            return None
        text = self._core.render_text()
        if self.render_mode == "ansi":
            return text
        print(text, end="")
        return None

    def save_replay(self, path: str | os.PathLike, title: str | None = None) -> None:
        """Writes the episode so far as a replay: one self-contained HTML
        page that plays it back on the layout drawing from the engine's event
        log (docs/replay.md). The episode must have been reset with
        ``options={"record_replay": True}``."""
        if title is None:
            title = f"{self.plant.name}, seed {self._core.seed}: stepped from Python"
        path = os.fspath(path)
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        self._core.save_replay(path, title)

    def close(self):
        """Nothing to release."""


class MhsAecEnv(_Common, AECEnv):
    """The AEC environment; see `mhs_des.env`."""

    metadata = {
        "name": "mhs_des_v0",
        "render_modes": ["human", "ansi"],
        "is_parallelizable": False,
    }

    def __init__(
        self,
        layout="three_loop",
        seed: int | None = None,
        hours: float | None = None,
        overrides: dict[str, Any] | None = None,
        render_mode: str | None = None,
        observation: str = "paper",
    ):
        AECEnv.__init__(self)
        self._setup(layout, seed, hours, overrides, render_mode, observation)
        self._live = False
        self.rewards = {}
        self._cumulative_rewards = {}
        self.terminations = {}
        self.truncations = {}
        self.infos = {}
        self.agent_selection = None

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        s = self._seeds.take(seed)
        self.agents = self.possible_agents[:]
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos = {a: {} for a in self.agents}
        self._skip_agent_selection = None
        self._core.set_record(bool((options or {}).get("record_replay", False)))
        first = self._core.reset(s, self.rewards, self._cumulative_rewards)
        if first is None:
            self.agent_selection = self.agents[0]
            self._finish()
        else:
            self.agent_selection = self.possible_agents[first]
            self._live = True

    def observe(self, agent):
        return self._core.observe(self._index[agent])

    def last(self, observe: bool = True):
        a = self.agent_selection
        return (
            self._core.observe(self._index[a]) if observe else None,
            self._cumulative_rewards[a],
            self.terminations[a],
            self.truncations[a],
            self.infos[a],
        )

    def step(self, action) -> None:
        if self._live:
            nxt = self._core.step(action)
            if nxt is not None:
                self.agent_selection = nxt
            else:
                self._finish()
            if self.render_mode == "human":
                self.render()
            return
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        self._was_dead_step(action)

    def _finish(self) -> None:
        """The episode ended (horizon: truncation; gridlock: termination):
        every agent gets one last turn, in id order, with its reward since its
        last decision; the only action then is None."""
        self._live = False
        flags = self.terminations if self._core.status == "terminated" else self.truncations
        tp = self._core.throughput
        for a in self.agents:
            flags[a] = True
            self.infos[a]["throughput"] = tp
        self.agent_selection = self.agents[0]


class MhsParallelEnv(_Common, ParallelEnv):
    """The parallel environment; see `mhs_des.parallel_env`."""

    metadata = {
        "name": "mhs_des_parallel_v0",
        "render_modes": ["human", "ansi"],
    }

    def __init__(
        self,
        layout="three_loop",
        seed: int | None = None,
        hours: float | None = None,
        overrides: dict[str, Any] | None = None,
        render_mode: str | None = None,
        observation: str = "paper",
    ):
        self._setup(layout, seed, hours, overrides, render_mode, observation)

    def reset(self, seed: int | None = None, options: dict | None = None):
        s = self._seeds.take(seed)
        self._core.set_record(bool((options or {}).get("record_replay", False)))
        first = self._core.reset(s)
        self.agents = self.possible_agents[:] if first is not None else []
        return self._core.parallel_obs_infos()

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        # One Rust call checks the action, steps, and builds all five dicts.
        obs, rewards, terminations, truncations, infos = self._core.parallel_step(actions)
        if self._core.selected is None:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos
