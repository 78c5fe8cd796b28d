"""The Ray examples, run as a user would (a subprocess, outside the source
tree): the Tune what-if sweep on a tiny grid always; the RLlib example only
where ray[rllib] and torch are installed (not in CI)."""

import importlib.util
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def _run(script, args, cwd):
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out.stdout


def test_tune_sweep_tiny_grid(tmp_path):
    pytest.importorskip("ray.tune")
    out = _run(
        "tune_sweep.py",
        ["--layout", "mini", "--pallets", "60,80", "--caps", "2,4", "--seeds", "3", "--num-cpus", "2", "--storage", str(tmp_path / "ray")],
        tmp_path,
    )
    print(out)
    lines = [l for l in out.splitlines() if l.strip()]
    assert "4 trials x 3 seeds" in out
    assert lines[-1].startswith("best: pallets")
    rows = [l.split() for l in lines if l.split()[:1] in (["60"], ["80"])]
    assert sorted((int(r[0]), int(r[1])) for r in rows) == [(60, 2), (60, 4), (80, 2), (80, 4)]
    # Every trial's figure is the Rust evaluator's on those seeds.
    import mhs_des

    for r in rows:
        ks = mhs_des.evaluate("mini", 3, overrides={"pallets": int(r[0]), "connector.cap": int(r[1])})
        assert float(r[2]) == pytest.approx(sum(k["throughput"] for k in ks) / 3, abs=0.05)


def _have(mod):
    try:
        return importlib.util.find_spec(mod) is not None
    except ModuleNotFoundError:
        return False


@pytest.mark.skipif(
    not (_have("torch") and _have("ray.rllib")),
    reason="needs ray[rllib] and torch (not in the CI requirements)",
)
def test_rllib_mappo_smoke(tmp_path):
    out = _run(
        "rllib_mappo.py",
        ["--layout", "mini", "--hours", "0.05", "--iters", "2", "--env-runners", "1", "--batch", "500", "--minibatch", "100", "--epochs", "1", "--eval-seeds", "2", "--num-cpus", "2"],
        tmp_path,
    )
    print(out)
    assert "evaluation on seeds" in out
