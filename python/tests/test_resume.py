"""`mhs_des.evaluate(log=..., resume=True)`: a killed evaluation resumes to
exactly the uninterrupted result; other arguments are refused by name."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

import mhs_des

ARGS = dict(layout="three_loop", seeds=24, incoming="high", hours=0.1, threads=2)


def test_resumed_evaluate_equals_uninterrupted(tmp_path):
    want = mhs_des.evaluate(**ARGS)
    log = str(tmp_path / "ev.progress.jsonl")
    script = (
        "import mhs_des, sys; "
        f"mhs_des.evaluate(**{ARGS!r}, log={log!r})"
    )
    for at in (0.3, 0.8, 1.5):
        if os.path.exists(log):
            os.remove(log)
        child = subprocess.Popen([sys.executable, "-c", script])
        time.sleep(at)
        child.send_signal(signal.SIGKILL)
        child.wait()
        got = mhs_des.evaluate(**ARGS, log=log, resume=True)
        assert got == want, f"killed at {at} s"
    # The log now holds every episode: a resume runs nothing and agrees.
    with open(log) as f:
        lines = f.read().splitlines()
    assert json.loads(lines[0])["command"] == "python.evaluate"
    assert len(lines) == 1 + 24
    assert mhs_des.evaluate(**ARGS, log=log, resume=True) == want


def test_torn_last_line_is_dropped(tmp_path):
    log = str(tmp_path / "t.progress.jsonl")
    want = mhs_des.evaluate(**ARGS, log=log)
    with open(log, "a") as f:
        f.write('{"k": "99", "v": {"thr')
    assert mhs_des.evaluate(**ARGS, log=log, resume=True) == want


def test_other_arguments_are_refused_by_name(tmp_path):
    log = str(tmp_path / "o.progress.jsonl")
    mhs_des.evaluate(**ARGS, log=log)
    other = dict(ARGS, incoming="medium")
    with pytest.raises(ValueError, match=r'incoming \("high" there, "medium" here\) differs'):
        mhs_des.evaluate(**other, log=log, resume=True)
    with pytest.raises(ValueError, match="needs the progress log"):
        mhs_des.evaluate(**ARGS, resume=True)
