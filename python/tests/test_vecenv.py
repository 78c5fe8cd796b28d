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


def test_threads_do_not_change_results():
    runs = []
    # 3 threads: chunks of uneven size, claimed by whichever thread is free.
    for threads in (1, 2, 3):
        v = mhs_des.VecEnv(8, layout="mini", seed=3, hours=0.02, threads=threads)
        obs, _ = v.reset()
        rng = np.random.default_rng(1)
        tps, obs_sum = [], 0.0
        for _ in range(600):
            obs, rew, term, trunc, info = v.step(v.sample_actions(obs, rng))
            obs_sum += float(obs["observation"].sum()) + float(rew.sum())
            tps += [int(x) for x in info["episode_throughput"] if x >= 0]
        runs.append((tps, obs_sum, list(info["seed"])))
    assert runs[0] == runs[1] == runs[2]
    assert len(runs[0][0]) > 8  # episodes ended and restarted on fresh seeds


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
