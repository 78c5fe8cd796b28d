"""The Python environments against the Rust CLI: same seed and heuristic,
same throughput (and the same KPIs)."""

import pathlib

import numpy as np
import pytest

import mhs_des
from mhs_des import policies

PAIRS = [("high", "rule"), ("medium", "rule"), ("low", "rule"), ("random", "random"), ("random", "rule")]


def _aec_throughput(seed, inc, jun, **kw):
    env = mhs_des.env(seed=seed, **kw)
    policy = policies.pair(inc, jun)
    env.reset()
    for agent in env.agent_iter():
        env.step(policy(env))
    return env.throughput, env.kpis()


@pytest.mark.parametrize("inc,jun", PAIRS)
@pytest.mark.parametrize("seed", [0, 7])
def test_aec_env_matches_cli(cli, inc, jun, seed):
    tp, kpis = _aec_throughput(seed, inc, jun)
    ref = cli("--seed", seed, "--policy", inc, "--junction", jun)
    assert tp == ref["throughput"]
    for k in ("putaways", "shipped", "overrides", "recirculations", "decisions", "events"):
        assert kpis[k] == ref[k], k


def test_parallel_env_matches_cli(cli):
    env = mhs_des.parallel_env(seed=3)
    policy = policies.pair(policies.high(), policies.rule())
    env.reset()
    while env.agents:
        env.step(policy.parallel_actions(env))
    assert env.throughput == cli("--seed", 3)["throughput"]


def test_mini_layout_matches_cli(cli):
    path = mhs_des._env._resolve_layout("mini")
    tp, _ = _aec_throughput(4, "high", "rule", layout="mini")
    assert tp == cli("--seed", 4, "--layout", path)["throughput"]


def test_short_horizon_matches_cli(cli):
    tp, _ = _aec_throughput(11, "low", "rule", hours=0.25)
    assert tp == cli("--seed", 11, "--policy", "low", "--hours", 0.25)["throughput"]


def test_custom_constants_match_cli(cli, tmp_path):
    f = tmp_path / "h.ron"
    f.write_text("High(c1:30.0,c2:20.0,c3:5.0)")
    env = mhs_des.env(seed=2)
    policy = policies.pair(policies.high(c1=30, c2=20, c3=5), "rule")
    env.reset()
    for _ in env.agent_iter():
        env.step(policy(env))
    assert env.throughput == cli("--seed", 2, "--policy", f)["throughput"]
    assert env.throughput == _aec_throughput(2, policies.parse(str(f)), "rule")[0]


def test_rust_evaluator_matches_cli(cli):
    ks = mhs_des.evaluate(seeds=[0, 5, 9], incoming="medium", junction="rule")
    assert [k["seed"] for k in ks] == [0, 5, 9]
    for k in ks:
        assert k["throughput"] == cli("--seed", k["seed"], "--policy", "medium")["throughput"]
    one = mhs_des.run_episode(seed=5, incoming="medium")
    assert one["throughput"] == ks[1]["throughput"]


def test_shipped_paper_checkpoint_matches_cli(cli):
    # A junction-only checkpoint given as the incoming policy takes the
    # junctions too (its incoming agents follow High), as on the CLI.
    repo = pathlib.Path(__file__).resolve().parents[2]
    layout = repo / "layouts" / "paper.ron"
    ck = str(repo / "policies" / "paper_marl.safetensors")
    k = mhs_des.run_episode(layout=layout, seed=3, incoming=ck)
    assert k["throughput"] == cli("--seed", 3, "--layout", layout, "--policy", ck)["throughput"]
    high = mhs_des.run_episode(layout=layout, seed=3, incoming="high")
    assert k["throughput"] != high["throughput"]


def test_tuned_constants_are_found_beside_the_layout_file(cli, tmp_path, monkeypatch):
    """`high` on a layout file takes the constants beside it, as the CLI
    does, wherever Python runs; a `policies/` in the working folder is not
    read; without constants the plant is untuned and says so."""
    repo = pathlib.Path(__file__).resolve().parents[2]
    layout = tmp_path / "plant" / "tiny.ron"
    layout.parent.mkdir()
    layout.write_text((repo / "layouts" / "tiny.ron").read_text())
    stray = tmp_path / "work" / "policies" / "tiny" / "high.ron"
    stray.parent.mkdir(parents=True)
    stray.write_text("High(c1: 0.0, c2: 0.0, c3: 0.0)\n")
    monkeypatch.chdir(tmp_path / "work")
    with pytest.warns(UserWarning, match="no tuned high constants"):
        untuned = mhs_des.run_episode(layout=layout, seed=1, incoming="high")
    assert untuned["throughput"] == cli("--seed", 1, "--layout", layout)["throughput"]
    own = layout.parent / "policies" / "tiny" / "high.ron"
    own.parent.mkdir(parents=True)
    own.write_text(stray.read_text())
    k = mhs_des.run_episode(layout=layout, seed=1, incoming="high")
    assert k["throughput"] == cli("--seed", 1, "--layout", layout)["throughput"]
    assert k["throughput"] == cli("--seed", 1, "--layout", layout, "--policy", own)["throughput"]
    assert k["throughput"] != untuned["throughput"]
    assert _aec_throughput(1, "high", "rule", layout=str(layout))[0] == k["throughput"]
    # A packaged layout taken by name looks for nothing inside the package.
    with pytest.warns(UserWarning, match="no layout file to look beside"):
        mhs_des.run_episode(layout="mini", seed=1, incoming="high")


def test_evaluator_overrides_match_cli(cli, tmp_path):
    plant = mhs_des.load_plant("three_loop", overrides={"pallets": 400, "connector.cap": 4})
    f = tmp_path / "l.ron"
    f.write_text(plant.layout_ron())
    k = mhs_des.evaluate(seeds=[1], overrides={"pallets": 400, "connector.cap": 4})[0]
    assert k["throughput"] == cli("--seed", 1, "--layout", f)["throughput"]


def test_vecenv_heuristic_matches_cli(cli):
    venv = mhs_des.VecEnv(3, seed=20, hours=0.25)
    policy = policies.pair("high", "rule")
    venv.reset()
    done = {}
    while len(done) < 3:
        obs, rew, term, trunc, info = venv.step(policy.batch(venv))
        for i in np.flatnonzero(trunc | term):
            done.setdefault(int(i), int(info["episode_throughput"][i]))
    for i, tp in done.items():
        assert tp == cli("--seed", 20 + i, "--hours", 0.25)["throughput"]


def test_policy_class_errors():
    env = mhs_des.env(seed=0)
    env.reset()
    high = policies.high()
    # seed 0 starts with a junction decision
    assert env.agent_class(env.agent_selection) == "junction"
    with pytest.raises(ValueError):
        high(env)
    assert policies.rule()(env) in (0, 1)
    with pytest.raises(ValueError):
        policies.pair("rule", "high")
    with pytest.raises(ValueError):
        policies.parse("no-such-policy")
    assert policies.random().decides_incoming and policies.random().decides_junction
