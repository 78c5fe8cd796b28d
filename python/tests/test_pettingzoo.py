"""PettingZoo's own conformance tests on both environments, and the
environments' conventions (spaces, masks, rewards, end of episode)."""

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test, state_test

import mhs_des

LAYOUTS = [
    ("three_loop", None),  # the full hour: api_test's 1000 cycles stop mid-episode
    ("three_loop", 0.1),  # 6 minutes: the episode ends inside the test
    ("mini", None),
    ("tiny", None),  # one agent
]


OBSERVATIONS = ["paper", "features"]


@pytest.mark.parametrize("observation", OBSERVATIONS)
@pytest.mark.parametrize("layout,hours", LAYOUTS)
def test_api_test(layout, hours, observation):
    api_test(mhs_des.env(layout=layout, hours=hours, seed=1, observation=observation), num_cycles=1000)


@pytest.mark.parametrize("observation", OBSERVATIONS)
@pytest.mark.parametrize("layout,hours", LAYOUTS)
def test_parallel_api_test(layout, hours, observation):
    parallel_api_test(mhs_des.parallel_env(layout=layout, hours=hours, seed=1, observation=observation), num_cycles=1000)


@pytest.mark.parametrize("observation", OBSERVATIONS)
@pytest.mark.parametrize("layout,hours", [("three_loop", None), ("mini", None)])
def test_seed_test(layout, hours, observation):
    seed_test(lambda: mhs_des.env(layout=layout, hours=hours, observation=observation), num_cycles=500)


@pytest.mark.parametrize("observation", OBSERVATIONS)
@pytest.mark.parametrize("layout,hours", [("three_loop", None), ("mini", 0.05)])
def test_parallel_seed_test(layout, hours, observation):
    parallel_seed_test(lambda: mhs_des.parallel_env(layout=layout, hours=hours, observation=observation), num_cycles=500)


@pytest.mark.parametrize("observation", OBSERVATIONS)
@pytest.mark.parametrize("layout,hours", [("three_loop", None), ("mini", 0.05), ("tiny", None)])
def test_state_test(layout, hours, observation):
    kw = dict(layout=layout, hours=hours, seed=1, observation=observation)
    state_test(mhs_des.env(**kw), mhs_des.parallel_env(**kw), num_cycles=300)


@pytest.mark.parametrize("layout,hours", [("three_loop", None), ("mini", 0.05)])
def test_api_test_with_state_in_observations(layout, hours):
    env = mhs_des.with_state(mhs_des.env(layout=layout, hours=hours, seed=1, observation="features"))
    api_test(env, num_cycles=300)
    env.reset(seed=3)
    obs, *_ = env.last()
    assert set(obs) == {"observation", "action_mask", "state"}
    assert np.array_equal(obs["state"], env.state()) and env.observation_space(env.agent_selection)["state"] is env.state_space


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


@pytest.mark.parametrize("observation", OBSERVATIONS)
def test_parallel_matches_aec(observation):
    # Same seed, same actions: the same turns, observations, states and rewards.
    aec = mhs_des.env(layout="mini", hours=0.05, observation=observation)
    par = mhs_des.parallel_env(layout="mini", hours=0.05, observation=observation)
    aec.reset(seed=9)
    obs, infos = par.reset(seed=9)
    rng = np.random.default_rng(9)
    steps = 0
    while par.agents:
        sel = [a for a in par.agents if infos[a]["event"]][0]
        assert aec.agent_selection == sel
        assert np.array_equal(aec.observe(sel)["observation"], obs[sel]["observation"])
        assert np.array_equal(aec.state(), par.state())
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


def test_features_observation_shapes_and_spaces():
    env = mhs_des.env(observation="features")
    env.reset(seed=0)
    assert env.observation_kind == "features" and mhs_des.env().observation_kind == "paper"
    assert mhs_des.OBSERVATIONS == ("paper", "features") and len(mhs_des.INCOMING_FEATURES) == 6
    for a in env.possible_agents:
        box = env.observation_space(a)["observation"]
        n = 20 * 6 if env.agent_class(a) == "incoming" else 4
        assert box.shape == (n,) and box.dtype == np.float32
        assert env.observe(a)["observation"].shape == (n,)
        assert env.observation_space(a).contains(env.observe(a))
    # three_loop: 44 paper numbers, 3 loops, time, 2 classes, 8 agents.
    assert env.state_space.shape == (58,) and env.state().shape == (58,)
    assert mhs_des.env().state_space.shape == (44,)


def test_features_and_state_agree_with_the_paper_observation():
    # Same seed, same actions: the option changes what is observed, not the
    # episode; the features' In and Out are the paper's, unscaled; the state
    # is the paper's state, then pallets per loop, time and who decides.
    paper = mhs_des.env(hours=0.1, observation="paper")
    feats = mhs_des.env(hours=0.1, observation="features")
    paper.reset(seed=4)
    feats.reset(seed=4)
    p = feats.plant
    ns, nj, na, nl = p.n_storages, p.n_junctions, p.n_agents, p.n_loops
    rng = np.random.default_rng(4)
    turns = 0
    for agent in feats.agent_iter():
        assert paper.agent_selection == agent
        obs, _, term, trunc, _ = feats.last()
        pobs, *_ = paper.last()
        assert np.array_equal(obs["action_mask"], pobs["action_mask"])
        state, pstate = feats.state(), paper.state()
        assert np.array_equal(state[: p.obs_len - 1], pstate)
        i = feats.possible_agents.index(agent)
        who = state[p.obs_len - 1 + nl + 1 :]
        if term or trunc:
            assert not who.any()
            feats.step(None)
            paper.step(None)
            continue
        assert state[p.obs_len - 1 + nl] == pytest.approx(feats.tick / p.horizon)
        junction = i >= p.n_incoming
        assert list(who[:2]) == [float(not junction), float(junction)] and list(np.flatnonzero(who[2:])) == [i]
        if not junction:
            rows = obs["observation"].reshape(ns, 6)
            in_s, out_s = rows[:, 0] * 4, rows[:, 1] * 4
            want_in = np.minimum(in_s / 16, 1)
            want_oi = np.clip((out_s - in_s + 16) / 32, 0, 1)
            assert np.allclose(pobs["observation"][1 : 1 + ns], want_in)
            assert np.allclose(pobs["observation"][1 + ns + nj :], want_oi)
            assert set(np.unique(rows[:, 4])) <= {0.0, 1.0}
        turns += 1
        a = int(rng.integers(feats.action_space(agent).n))
        feats.step(a)
        paper.step(a)
    assert turns > 100 and feats.throughput == paper.throughput


@pytest.mark.parametrize("make", [mhs_des.env, mhs_des.parallel_env, lambda **kw: mhs_des.VecEnv(2, **kw)])
def test_a_bad_observation_word_names_the_choices(make):
    with pytest.raises(ValueError, match='"paper".*"features"'):
        make(observation="feature")


def test_a_layout_problem_names_its_line_as_the_command_line_does():
    import os

    f = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "layouts", "unreachable.ron")
    with pytest.raises(ValueError, match=r"line 21: loops\[1\]\.nodes\[1\]: S2 cannot reach I1"):
        mhs_des.env(layout=f)


def test_the_generalist_serves_any_plant_from_python():
    p = mhs_des.policies.parse("general")
    assert "general" in p.name
    ks = mhs_des.evaluate("tiny", seeds=2, incoming="general", junction="general")
    assert len(ks) == 2 and all(k["throughput"] > 0 for k in ks)


def test_a_checkpoint_serves_what_if_variants_from_python():
    import os

    ring4 = os.path.join(os.path.dirname(__file__), "..", "..", "layouts", "ring4.ron")
    for overrides in ({"demand_scale": 1.2}, {"pallets": 100}):
        ks = mhs_des.evaluate(ring4, seeds=2, incoming="marl", junction="marl", overrides=overrides)
        assert len(ks) == 2 and all(k["throughput"] > 0 for k in ks)
