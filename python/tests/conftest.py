"""Shared fixtures: the CLI binary used by the cross-checks."""

import os
import pathlib
import subprocess
import json

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli():
    """Runs ``mhs-des`` (``$MHS_DES_BIN``, else ``target/release/mhs-des``)
    and returns its ``--json`` KPIs."""
    path = os.environ.get("MHS_DES_BIN") or str(REPO / "target" / "release" / "mhs-des")
    if not os.path.exists(path):
        pytest.fail(f"{path} not found: build it with `cargo build --release` (or set MHS_DES_BIN)")

    def run(*args):
        out = subprocess.run([path, "run", "--json", *map(str, args)], check=True, capture_output=True, text=True)
        return json.loads(out.stdout)

    return run
