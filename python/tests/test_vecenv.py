"""The batched vector env."""

import numpy as np
import pytest

import mhs_des


def test_shapes_and_dtypes():
    v = mhs_des.VecEnv(5, seed=0)
    obs, info = v.reset()
    assert obs["observation"].shape == (5, 45) and obs["observation"].dtype == np.float32
    assert obs["action_mask"].shape == (5, 20) and obs["action_mask"].dtype == np.int8
    assert obs["agent"].shape == (5,)
    assert list(info["seed"]) == [0, 1, 2, 3, 4]
    for i, a in enumerate(obs["agent"]):
        assert obs["action_mask"][i].sum() == v.n_actions[a]
    obs, rew, term, trunc, info = v.step(v.sample_actions())
    assert rew.shape == (5,) and rew.dtype == np.float32
    assert term.dtype == np.bool_ and trunc.dtype == np.bool_
    assert info["final_reward"].shape == (5, 8)


def test_matches_aec_env():
    # Plant i of VecEnv(seed=s) plays the same episode as env(seed=s+i) under the same actions.
    n, s = 3, 40
    v = mhs_des.VecEnv(n, layout="mini", seed=s, hours=0.03)
    envs = [mhs_des.env(layout="mini", seed=s + i, hours=0.03) for i in range(n)]
    for e in envs:
        e.reset()
    obs, _ = v.reset()
    rng = np.random.default_rng(0)
    finished = {}
    for _ in range(400):
        acts = v.sample_actions(obs, rng)
        for i, e in enumerate(envs):
            if i in finished:
                continue
            assert e.possible_agents[obs["agent"][i]] == e.agent_selection
            assert np.array_equal(obs["observation"][i], e.observe(e.agent_selection)["observation"])
            e.step(int(acts[i]))
        obs, rew, term, trunc, info = v.step(acts)
        for i, e in enumerate(envs):
            if i in finished:
                continue
            if trunc[i]:
                finished[i] = True
                assert info["episode_throughput"][i] == e.throughput
                for a in e.possible_agents:
                    assert info["final_reward"][i][e.possible_agents.index(a)] == pytest.approx(e._cumulative_rewards[a], abs=1e-5)
            else:
                assert rew[i] == pytest.approx(e._cumulative_rewards[e.agent_selection], abs=1e-5)
        if len(finished) == n:
            break
    assert len(finished) == n


@pytest.mark.parametrize("n", [8, 37])
def test_threads_do_not_change_results(n):
    runs = []
    # 3 threads: uneven home runs of plants, chunks of uneven size, the last
    # ones taken by whichever thread is free.
    for threads in (1, 2, 3):
        v = mhs_des.VecEnv(n, layout="mini", seed=3, hours=0.02, threads=threads)
        obs, _ = v.reset()
        rng = np.random.default_rng(1)
        tps, obs_sum = [], 0.0
        for _ in range(600):
            obs, rew, term, trunc, info = v.step(v.sample_actions(obs, rng))
            obs_sum += float(obs["observation"].sum()) + float(rew.sum())
            tps += [int(x) for x in info["episode_throughput"] if x >= 0]
        runs.append((tps, obs_sum, list(info["seed"])))
    assert runs[0] == runs[1] == runs[2]
    assert len(runs[0][0]) > n  # episodes ended and restarted on fresh seeds


def test_reset_seeds_and_errors():
    v = mhs_des.VecEnv(2, seed=10)
    _, info = v.reset()
    assert list(info["seed"]) == [10, 11]
    v.step(v.sample_actions())
    _, info = v.reset()
    assert list(info["seed"]) == [12, 13]  # the next seeds
    _, info = v.reset(seed=100)
    assert list(info["seed"]) == [100, 101]
    with pytest.raises(ValueError):
        v.step([0])
    with pytest.raises(ValueError):
        v.step([99, 99])
    with pytest.raises(ValueError):
        mhs_des.VecEnv(0)
    # Fractions are refused, not truncated; whole floats are taken.
    with pytest.raises(TypeError, match=r"whole numbers.*0\.5 at index 1"):
        v.step(np.array([0.0, 0.5]))
    with pytest.raises(TypeError, match="whole numbers"):
        v.step(["a", "b"])
    with pytest.raises(ValueError, match="threads must be at least 1"):
        mhs_des.VecEnv(4, threads=0)


def test_evaluate_refuses_bad_seeds_and_threads():
    for bad in (-3, 0):
        with pytest.raises(ValueError, match="at least 1"):
            mhs_des.evaluate("tiny", seeds=bad)
    with pytest.raises(ValueError, match="outside"):
        mhs_des.evaluate("tiny", seeds=[1, -2])
    with pytest.raises(ValueError, match="whole number"):
        mhs_des.evaluate("tiny", seeds=[1.5])
    with pytest.raises(ValueError, match="empty"):
        mhs_des.evaluate("tiny", seeds=[])
    with pytest.raises(ValueError, match="threads"):
        mhs_des.evaluate("tiny", seeds=2, threads=0)
    assert len(mhs_des.evaluate("tiny", seeds=[1.0, 2])) == 2


def test_sample_actions_is_the_numpy_formula():
    v = mhs_des.VecEnv(16, seed=5)
    obs, _ = v.reset()
    for _ in range(50):
        a = v.sample_actions(obs, np.random.default_rng(7))
        u = np.random.default_rng(7).random(16)
        assert np.array_equal(a, (u * v.n_actions[obs["agent"]]).astype(np.int64))
        obs, *_ = v.step(a)


def test_a_bad_action_steps_no_plant():
    v = mhs_des.VecEnv(3, seed=2)
    obs, _ = v.reset()
    for bad in (-1, int(v.n_actions[obs["agent"][1]])):
        acts = np.zeros(3, dtype=np.int64)
        acts[1] = bad
        with pytest.raises(ValueError, match="plant 1"):
            v.step(acts)
    # Nothing moved: the same actions from here give what a fresh VecEnv gives.
    w = mhs_des.VecEnv(3, seed=2)
    w.reset()
    a = v.sample_actions(obs, np.random.default_rng(0))
    o1, r1, *_ = v.step(a)
    o2, r2, *_ = w.step(a)
    assert np.array_equal(o1["observation"], o2["observation"]) and np.array_equal(r1, r2)


def test_features_rows_are_padded_and_match_the_aec_env():
    n, s = 3, 20
    v = mhs_des.VecEnv(n, layout="mini", seed=s, hours=0.03, observation="features")
    envs = [mhs_des.env(layout="mini", seed=s + i, hours=0.03, observation="features") for i in range(n)]
    for e in envs:
        e.reset()
    p = v.plant
    assert v.observation_kind == "features" and v.obs_width == p.n_storages * 6
    assert list(v.obs_lens) == [p.n_storages * 6] * p.n_incoming + [4] * p.n_junctions
    assert list(v.is_junction) == [False] * p.n_incoming + [True] * p.n_junctions
    assert v.state_space == envs[0].state_space
    obs, _ = v.reset()
    assert obs["observation"].shape == (n, v.obs_width)
    rng = np.random.default_rng(2)
    seen = set()
    for _ in range(300):
        state = v.state()
        assert state.shape == (n, v.state_space.shape[0]) and state.dtype == np.float32
        acts = v.sample_actions(obs, rng)
        for i, e in enumerate(envs):
            if e.agent_selection is None or not e.agents:
                continue
            a = int(obs["agent"][i])
            assert e.possible_agents[a] == e.agent_selection
            k = v.obs_lens[a]
            assert np.array_equal(obs["observation"][i][:k], e.observe(e.agent_selection)["observation"])
            assert not obs["observation"][i][k:].any()
            assert np.array_equal(state[i], e.state())
            assert v.single_observation_space["observation"].contains(obs["observation"][i])
            seen.add(bool(v.is_junction[a]))
            e.step(int(acts[i]))
        obs, rew, term, trunc, info = v.step(acts)
        if term.any() or trunc.any():
            break
    assert seen == {False, True}


def test_paper_state_is_the_observation_without_the_id():
    v = mhs_des.VecEnv(4, seed=1)
    obs, _ = v.reset()
    assert v.observation_kind == "paper" and v.obs_width == v.obs_len == 45
    assert list(v.obs_lens) == [45] * 8
    for _ in range(20):
        assert np.array_equal(v.state(), obs["observation"][:, 1:])
        obs, *_ = v.step(v.sample_actions(obs))
