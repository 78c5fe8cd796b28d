"""`mhs_des.train` on a local Ray instance: the checkpoint is the CLI's,
byte for byte, for one plant and for a family; a worker that dies costs a
retry, never a result; a task that keeps failing leaves no checkpoint, and
the run resumes from its progress log to the same bytes."""

import os
import pathlib
import subprocess

import pytest

import mhs_des

ray = pytest.importorskip("ray")

REPO = pathlib.Path(__file__).resolve().parents[2]
TINY = str(REPO / "layouts" / "tiny.ron")
RING4 = str(REPO / "layouts" / "ring4.ron")
# A budget that runs in seconds and still goes through every stage: both
# searches, the selection and the held-out report.
FLAGS = dict(warm_iters=2, fine_iters=1, population=4, elite=2, train_seeds=3, eval_seeds=2, test_seeds=3, quiet=True)


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    """One local Ray instance for the module (starting one costs seconds)."""
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING", _temp_dir=str(tmp_path_factory.mktemp("r")))
    yield
    ray.shutdown()


def cli_train(target_words, out, flags=FLAGS):
    path = os.environ.get("MHS_DES_BIN") or str(REPO / "target" / "release" / "mhs-des")
    if not os.path.exists(path):
        pytest.fail(f"{path} not found: build it with `cargo build --release` (or set MHS_DES_BIN)")
    words = [path, "train", *target_words, "--out", str(out), *mhs_des.flag_words(flags)]
    subprocess.run(words, check=True, capture_output=True, text=True)
    return pathlib.Path(out).read_bytes()


def test_one_plant_is_the_cli_checkpoint(local_ray, tmp_path):
    want = cli_train(["--layout", TINY], tmp_path / "cli.safetensors")
    got = mhs_des.train(TINY, tmp_path / "ray.safetensors", seeds_per_task=2, **FLAGS)
    assert (tmp_path / "ray.safetensors").read_bytes() == want
    assert got["out"] == str(tmp_path / "ray.safetensors")
    assert got["selected"] in ("start", "warm", "fine")
    assert [c["against"] for c in got["held_out"]] == ["high", "medium"]
    # The learning curve beside it is the CLI's too.
    assert (tmp_path / "ray.csv").read_text() == (tmp_path / "cli.csv").read_text()


def test_a_family_is_the_cli_checkpoint(local_ray, tmp_path):
    family = [TINY, RING4]
    flags = dict(FLAGS, train_seeds=2, population=3)
    want = cli_train(["--family", ",".join(family)], tmp_path / "cli.safetensors", flags)
    got = mhs_des.train(family, tmp_path / "ray.safetensors", **flags)
    assert (tmp_path / "ray.safetensors").read_bytes() == want
    assert len(got["held_out"]) == 2


def test_a_worker_that_dies_costs_a_retry_not_a_result(local_ray, tmp_path):
    marker = str(tmp_path / "died")

    # Defined here so that Ray ships it by value to the workers.
    def dies_once(layout_json, task_json):
        if not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)  # the worker process dies mid-task
        return mhs_des._core.run_task(layout_json, task_json)

    task = ray.remote(num_cpus=1, max_retries=0)(dies_once)
    want = cli_train(["--layout", TINY], tmp_path / "cli.safetensors")
    mhs_des.train(TINY, tmp_path / "ray.safetensors", task=task, **FLAGS)
    assert os.path.exists(marker), "no worker died: the test tested nothing"
    assert (tmp_path / "ray.safetensors").read_bytes() == want


def test_a_task_that_keeps_failing_leaves_no_checkpoint_and_resumes(local_ray, tmp_path):
    out = tmp_path / "ray.safetensors"
    calls = str(tmp_path / "calls")

    def fails_after_a_while(layout_json, task_json):
        # Answers the first batches, then fails for good: a run cut in
        # the middle of its search.
        with open(calls, "a") as f:
            f.write("x")
        if os.path.getsize(calls) > 12:
            raise OSError("the node went away")
        return mhs_des._core.run_task(layout_json, task_json)

    task = ray.remote(num_cpus=1, max_retries=0)(fails_after_a_while)
    with pytest.raises(RuntimeError, match="the node went away"):
        mhs_des.train(TINY, out, task=task, max_retries=1, **FLAGS)
    assert not out.exists(), "a failed run wrote a checkpoint"
    log = out.with_suffix(".progress.jsonl")
    assert len(log.read_text().splitlines()) >= 2, "the cut run logged no iteration"
    mhs_des.train(TINY, out, resume=True, **FLAGS)
    want = cli_train(["--layout", TINY], tmp_path / "cli.safetensors")
    assert out.read_bytes() == want


def test_flags_are_the_clis():
    # Checked by the CLI's own parser before Ray is touched.
    with pytest.raises(ValueError, match="--warm-itres"):
        mhs_des.train(TINY, "x.safetensors", warm_itres=3)
    with pytest.raises(ValueError, match="--population"):
        mhs_des.train(TINY, "x.safetensors", population="many")
    assert mhs_des.flag_words(dict(warm_iters=2, quiet=True, unpaired=False, family=["a", "b"])) == [
        "--warm-iters",
        "2",
        "--quiet",
        "--family",
        "a,b",
    ]


def test_only_the_search_recipe_runs_on_ray(local_ray, tmp_path):
    with pytest.raises(RuntimeError, match="only --recipe search"):
        mhs_des.train(TINY, tmp_path / "m.safetensors", recipe="mappo", quiet=True)
