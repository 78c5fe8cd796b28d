"""`save_replay`: an episode stepped from Python, written as the replay page
`mhs-des run --replay` writes, built from the engine's event log."""

import json
import re

import numpy as np
import pytest

import mhs_des


def _page_data(path):
    html = path.read_text(encoding="utf-8")
    m = re.search(r'<script type="application/json" id="replay-data">(.*?)</script>', html, re.S)
    assert m, "no embedded data"
    return html, json.loads(m.group(1))


def _throughput_from_log(log):
    """Put-aways and shipments, from the log's Start (job) and Done records."""
    job, tp = {}, 0
    for k, e, i in zip(log["k"], log["e"], log["i"]):
        if k == 6:
            job[e] = i
        elif k == 2 and job.get(e) in (1, 3):
            tp += 1
    return tp


def test_save_replay_of_a_stepped_episode(tmp_path):
    env = mhs_des.env(layout="three_loop", hours=0.1)
    env.reset(seed=4, options={"record_replay": True})
    rng = np.random.default_rng(0)
    for agent in env.agent_iter():
        obs, _, term, trunc, _ = env.last()
        if term or trunc:
            env.step(None)
            continue
        env.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    out = tmp_path / "replay.html"
    env.save_replay(out)
    html, data = _page_data(out)
    kpis = env.kpis()
    assert html.startswith("<!DOCTYPE html>")
    # Self-contained: nothing to fetch.
    assert not re.search(r'\ssrc=|href="(?!data:)', html)
    assert data["ticks"] == kpis["ticks"] == env.tick
    assert data["seed"] == 4
    assert _throughput_from_log(data["log"]) == kpis["throughput"] == env.throughput > 0
    decides = sum(1 for k in data["log"]["k"] if k == 4)
    assert decides == sum(kpis["decisions"])


def test_save_replay_needs_a_recorded_episode(tmp_path):
    env = mhs_des.parallel_env(layout="tiny")
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="record_replay"):
        env.save_replay(tmp_path / "x.html")
