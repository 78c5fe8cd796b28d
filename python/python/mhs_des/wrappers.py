"""`with_state`: the global state inside every observation, for learners
that hand a policy nothing but its observation (RLlib's ``PettingZooEnv``
does): a centralised critic then reads ``obs["state"]`` while the actor reads
``obs["observation"]``."""

from __future__ import annotations

from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseWrapper


class StateInObservation(BaseWrapper):
    """An AEC environment whose observation dicts also hold ``"state"``: the
    environment's `state()` when the observation is taken (at an agent's
    turn: the state at its decision, with it as the one who decides). The
    ``"state"`` space is the environment's ``state_space``."""

    def __init__(self, env):
        super().__init__(env)
        self.observation_spaces = {
            a: spaces.Dict({**env.observation_space(a).spaces, "state": env.state_space})
            for a in env.possible_agents
        }

    def observation_space(self, agent):
        """The agent's observation space with ``"state"`` (the same object
        on every call)."""
        return self.observation_spaces[agent]

    def observe(self, agent):
        obs = self.env.observe(agent)
        return {**obs, "state": self.env.state()}


def with_state(env) -> StateInObservation:
    """``env`` (an AEC env of `mhs_des.env`) with the global state in every
    observation dict (see `StateInObservation`)."""
    return StateInObservation(env)
