"""PettingZoo's own conformance tests on both environments, and the
environments' conventions (spaces, masks, rewards, end of episode)."""

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test

import mhs_des

LAYOUTS = [
    ("three_loop", None),  # the full hour: api_test's 1000 cycles stop mid-episode
    ("three_loop", 0.1),  # 6 minutes: the episode ends inside the test
    ("mini", None),
    ("tiny", None),  # one agent
]


@pytest.mark.parametrize("layout,hours", LAYOUTS)
def test_api_test(layout, hours):
    api_test(mhs_des.env(layout=layout, hours=hours, seed=1), num_cycles=1000)


@pytest.mark.parametrize("layout,hours", LAYOUTS)
def test_parallel_api_test(layout, hours):
    parallel_api_test(mhs_des.parallel_env(layout=layout, hours=hours, seed=1), num_cycles=1000)


@pytest.mark.parametrize("layout,hours", [("three_loop", None), ("mini", None)])
def test_seed_test(layout, hours):
    seed_test(lambda: mhs_des.env(layout=layout, hours=hours), num_cycles=500)


@pytest.mark.parametrize("layout,hours", [("three_loop", None), ("mini", 0.05)])
def test_parallel_seed_test(layout, hours):
    parallel_seed_test(lambda: mhs_des.parallel_env(layout=layout, hours=hours), num_cycles=500)


def test_spaces_are_cached_and_shaped():
    env = mhs_des.env()
    env.reset(seed=0)
    assert env.possible_agents == [f"incoming_{i}" for i in range(4)] + [f"junction_{i}" for i in range(4)]
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        assert env.observation_space(a)["observation"].shape == (45,)
    assert env.action_space("incoming_0").n == 20
    assert env.action_space("junction_3").n == 2
    assert [env.agent_node(a) for a in env.possible_agents] == ["I1", "I2", "I3", "I4", "J12", "J21", "J23", "J32"]
    # spaces belong to the instance (seeding one env's spaces leaves another's alone)
    assert mhs_des.env().action_space("incoming_0") is not env.action_space("incoming_0")


def test_aec_observation_and_masks():
    env = mhs_des.env(seed=5)
    env.reset()
    obs, reward, term, trunc, info = env.last()
    assert obs["observation"].dtype == np.float32 and obs["observation"].shape == (45,)
    assert obs["action_mask"].dtype == np.int8
    assert obs["action_mask"].all() and reward == 0.0 and not term and not trunc
    sel = env.agent_selection
    i = env.possible_agents.index(sel)
    assert obs["observation"][0] == pytest.approx(i / 7)
    for a in env.possible_agents:
        if a != sel:
            assert not env.observe(a)["action_mask"].any()
    assert np.array_equal(env.state(), obs["observation"][1:])


def _play(env, rng, policy=None):
    """Plays an AEC episode with random (or policy) actions; returns each
    agent's sum of rewards and the number of live turns."""
    totals = dict.fromkeys(env.possible_agents, 0.0)
    turns = 0
    for agent in env.agent_iter():
        obs, reward, term, trunc, info = env.last()
        totals[agent] += reward
        if term or trunc:
            env.step(None)
            continue
        turns += 1
        a = policy(env) if policy else int(rng.integers(env.action_space(agent).n))
        env.step(a)
    return totals, turns


def test_rewards_follow_model_md():
    # Each agent's rewards sum to 0.01 * the throughput completed after its
    # first decision; the first turn carries 0.
    env = mhs_des.env(hours=0.2)
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    first_tp = {}
    totals = dict.fromkeys(env.possible_agents, 0.0)
    for agent in env.agent_iter():
        obs, reward, term, trunc, info = env.last()
        totals[agent] += reward
        if agent not in first_tp:
            assert reward == 0.0
            first_tp[agent] = env.throughput
        if term or trunc:
            assert trunc and not term
            assert info["throughput"] == env.throughput
            env.step(None)
            continue
        env.step(int(rng.integers(env.action_space(agent).n)))
    assert not env.agents
    end = env.throughput
    assert end == env.kpis()["throughput"] > 0
    for a, t in totals.items():
        assert t == pytest.approx(0.01 * (end - first_tp[a]))


def test_episode_end_and_reset():
    env = mhs_des.env(layout="mini", hours=0.02)
    env.reset(seed=1)
    totals, turns = _play(env, np.random.default_rng(1))
    assert turns > 0 and env.agents == []
    assert env.tick == env.plant.horizon
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset()  # next seed
    assert env._core.seed == 2 and len(env.agents) == env.max_num_agents


def test_several_turns_in_a_row_allowed():
    env = mhs_des.env(seed=0)
    env.reset()
    prev, repeats = None, 0
    rng = np.random.default_rng(0)
    for _ in range(2000):
        a = env.agent_selection
        repeats += a == prev
        prev = a
        env.step(int(rng.integers(env.action_space(a).n)))
    assert repeats > 0


def test_gridlock_terminates():
    # A full loop with no goods and no orders can never move: the engine
    # stops at once (before any decision) and every agent is terminated.
    jam = {"pallets": 80, "incoming.arrivals_per_hour": 0.0, "orders.per_hour": 0.0}
    env = mhs_des.env(layout="tiny", overrides=jam)
    env.reset(seed=0)
    obs, reward, term, trunc, info = env.last()
    assert term and not trunc and not obs["action_mask"].any()
    env.step(None)
    assert env.agents == []
    assert env.kpis()["gridlock"] is not None and env.tick < env.plant.horizon
    par = mhs_des.parallel_env(layout="tiny", overrides=jam)
    obs, infos = par.reset(seed=0)
    assert par.agents == [] and not infos["incoming_0"]["event"]


def test_bad_actions():
    env = mhs_des.env(seed=0)
    env.reset()
    n = env.action_space(env.agent_selection).n
    with pytest.raises(ValueError):
        env.step(n)
    with pytest.raises(ValueError):
        env.step(-1)
    with pytest.raises(ValueError):
        env.step(None)
    with pytest.raises(TypeError):
        env.step("a")
    env.step(np.int32(0))  # numpy integers are fine


def test_parallel_convention():
    env = mhs_des.parallel_env(layout="mini", hours=0.05, seed=3)
    obs, infos = env.reset()
    steps = 0
    while env.agents:
        events = [a for a in env.agents if infos[a]["event"]]
        assert len(events) == 1
        for a in env.agents:
            assert obs[a]["action_mask"].any() == (a in events)
            assert obs[a]["observation"].shape == (env.plant.obs_len,)
        # only the acting agent's action counts; others may be absent
        obs, rew, term, trunc, infos = env.step({events[0]: 1})
        assert set(rew) == set(env.possible_agents)
        steps += 1
    assert all(trunc.values()) and not any(term.values())
    assert steps > 10
    with pytest.raises(RuntimeError):
        env.step({})


def test_parallel_missing_action():
    env = mhs_des.parallel_env(seed=0)
    obs, infos = env.reset()
    idle = [a for a in env.agents if not infos[a]["event"]]
    with pytest.raises(ValueError):
        env.step({a: 0 for a in idle})


def test_parallel_matches_aec():
    # Same seed, same actions: the same turns, observations and rewards.
    aec = mhs_des.env(layout="mini", hours=0.05)
    par = mhs_des.parallel_env(layout="mini", hours=0.05)
    aec.reset(seed=9)
    obs, infos = par.reset(seed=9)
    rng = np.random.default_rng(9)
    steps = 0
    while par.agents:
        sel = [a for a in par.agents if infos[a]["event"]][0]
        assert aec.agent_selection == sel
        assert np.array_equal(aec.observe(sel)["observation"], obs[sel]["observation"])
        act = int(rng.integers(par.action_space(sel).n))
        aec.step(act)
        obs, rew, term, trunc, infos = par.step({sel: act})
        assert rew == aec.rewards
        steps += 1
    assert steps > 50
    assert aec.throughput == par.throughput
    assert all(aec.truncations.values())


def test_render():
    env = mhs_des.env(render_mode="ansi", layout="mini")
    env.reset(seed=0)
    text = env.render()
    assert "mini seed 0" in text and "throughput" in text and "turn:" in text
    quiet = mhs_des.env()
    quiet.reset(seed=0)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        assert quiet.render() is None
    with pytest.raises(ValueError):
        mhs_des.env(render_mode="rgb_array")


def test_overrides_and_layouts():
    p = mhs_des.load_plant("three_loop", overrides={"pallets": 400, "connector.cap": 3})
    assert p.pallets == 400
    assert "cap 3" in p.summary()
    p = mhs_des.load_plant("three_loop", overrides={"connector[J12].cap": 2, "node[S1].buffer": 9})
    assert "J12 -> M12: 12 m, cap 2" in p.summary()
    assert "mini" in mhs_des.packaged_layouts()
    assert mhs_des.load_plant("mini").n_agents == 4
    assert mhs_des.load_plant("tiny", hours=0.5).horizon == 18000
    for bad in [{"palets": 1}, {"connector[9].cap": 1}, {"pallets": 10**7}, {"pallets": "many"}, {"conveyor.speed": float("nan")}]:
        with pytest.raises(ValueError):
            mhs_des.load_plant("three_loop", overrides=bad)
    with pytest.raises(ValueError):
        mhs_des.load_plant("no_such_layout")
    with pytest.raises(ValueError):
        mhs_des.env(hours=-1)
