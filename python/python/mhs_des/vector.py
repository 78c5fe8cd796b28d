"""`VecEnv`: n plants stepped together inside Rust."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from . import _core
from ._env import load_plant, observation_boxes


class VecEnv:
    """``n`` independent plants stepped together: each `step` answers the
    pending decision of every plant and runs each to its next decision, on
    Rust threads with the GIL released. Results come back as numpy arrays
    with one row per plant (no per-agent objects).

    Turn-based like the AEC env: ``obs["agent"][i]`` is the agent whose
    decision is pending in plant ``i``, ``obs["observation"][i]`` its
    observation, ``obs["action_mask"][i]`` ones for its legal actions (the
    first ``n_actions[agent]`` columns). ``reward[i]`` is that agent's
    docs/semantics.md reward for its previous decision (0 at its first). A plant whose
    episode ends (``terminated``: gridlock, ``truncated``: horizon) starts its
    next episode at once; ``info["final_reward"][i]`` then holds each agent's
    reward since its last decision until the end, and
    ``info["episode_throughput"][i]`` the ended episode's throughput (-1
    elsewhere). Plant ``i`` plays seeds ``seed + i``, ``seed + n + i``, ...

    ``observation`` is as for `mhs_des.env`. With ``"features"`` the two
    classes' observations differ in length, and the rows are padded: row
    ``i`` is ``obs_width`` wide (the longest observation), its first
    ``obs_lens[obs["agent"][i]]`` numbers are the observation and the rest
    zeros; ``is_junction[obs["agent"][i]]`` says the class.
    `state` gives every plant's global state at its pending decision.
    """

    def __init__(
        self,
        n: int,
        layout="three_loop",
        seed: int = 0,
        hours: float | None = None,
        overrides: dict[str, Any] | None = None,
        threads: int | None = None,
        observation: str = "paper",
    ):
        self.plant = load_plant(layout, hours, overrides)
        self._core = _core.VecEnv(self.plant, int(n), int(seed), threads, observation)
        #: What the agents observe: ``"paper"`` or ``"features"``.
        self.observation_kind = self._core.observation
        self.num_envs = int(n)
        self.possible_agents = list(self.plant.agent_names)
        self.n_agents = len(self.possible_agents)
        self.n_actions = np.asarray(self.plant.n_actions, dtype=np.int64)
        self.max_actions = self._core.max_actions
        #: The paper's observation length (every agent's with ``"paper"``).
        self.obs_len = self.plant.obs_len
        #: Width of the observation rows: the longest observation.
        self.obs_width = self._core.obs_width
        #: Each agent's observation length.
        self.obs_lens = np.asarray(self._core.obs_lens, dtype=np.int64)
        #: Each agent's class: True for a junction.
        self.is_junction = np.arange(self.n_agents) >= self.plant.n_incoming
        boxes, self.state_space = observation_boxes(
            self.plant, self.observation_kind, self._core.obs_lens, self._core.state_len
        )
        low = np.min([np.pad(b.low, (0, self.obs_width - b.shape[0])) for b in boxes], axis=0)
        high = np.max([np.pad(b.high, (0, self.obs_width - b.shape[0])) for b in boxes], axis=0)
        self.single_observation_space = spaces.Dict(
            {
                "observation": spaces.Box(low, high, dtype=np.float32),
                "action_mask": spaces.Box(0, 1, (self.max_actions,), np.int8),
            }
        )
        self.single_action_space = spaces.Discrete(self.max_actions)
        self._obs = None

    @property
    def threads(self) -> int:
        """Rust threads stepping the plants."""
        return self._core.threads

    def reset(self, seed: int | None = None):
        """Restarts every plant (with ``seed``: plant ``i`` plays ``seed + i``;
        without: each moves on to its next seed). Returns ``(obs, info)``."""
        obs, _, _, _, info = self._core.reset(seed)
        self._obs = obs
        return obs, info

    def step(self, actions):
        """Answers every plant's pending decision; returns ``(obs, reward,
        terminated, truncated, info)`` as numpy arrays (see the class)."""
        a = np.asarray(actions)
        if a.dtype.kind not in "iu":
            # A float array would be truncated (0.5 -> 0): take whole
            # numbers only, and say which one is not.
            flat = a.reshape(-1)
            if a.dtype.kind == "f":
                bad = ~(np.isfinite(flat) & (flat == np.round(flat)))
            else:
                bad = np.ones(flat.shape, dtype=bool)
            if bad.any():
                i = int(np.argmax(bad))
                raise TypeError(
                    f"VecEnv.step: actions must be whole numbers (an integer array); "
                    f"got dtype {a.dtype} with {flat[i].item()!r} at index {i}"
                )
        a = np.ascontiguousarray(a, dtype=np.int64).reshape(-1)
        out = self._core.step(a)
        self._obs = out[0]
        return out

    def state(self) -> np.ndarray:
        """Every plant's global state at its pending decision, float32
        ``(num_envs, state_space.shape[0])``: as the AEC env's ``state()``
        (with ``"features"``: who decides is ``obs["agent"]``)."""
        return self._core.state()

    def sample_actions(self, obs=None, rng: np.random.Generator | None = None) -> np.ndarray:
        """Uniformly random legal actions for the pending agents:
        ``(u * n_actions[agent]).astype(np.int64)`` with ``u = rng.random(n)``
        (computed in Rust, one call instead of four numpy operations)."""
        obs = self._obs if obs is None else obs
        if obs is None:
            raise RuntimeError("call reset() first")
        rng = np.random.default_rng() if rng is None else rng
        agent = np.ascontiguousarray(obs["agent"], dtype=np.int64)
        return self._core.scale_actions(agent, rng.random(self.num_envs))

    def close(self):
        """Nothing to release."""

    def __repr__(self) -> str:
        return (
            f"mhs_des.VecEnv(n={self.num_envs}, layout={self.plant.name!r}, threads={self.threads}, "
            f"observation={self.observation_kind!r})"
        )
