"""The user's path, ``gcs simulate --json``, prints exactly the stored summaries.

``tests/support/data/simulate_cli_reference_*.json`` are the JSON lines the command printed with the code
before the speed work (commit 7d1fcc2), for the two commands below; the summary must be equal
field for field (JSON floats round-trip exactly).  One command uses two worker processes, so the
chunking over processes is covered too.  Keys added since (``parameters.vehicle_model``, ``mean_step_s``)
are stored with their defaults' values: the default step model is the paper's, unchanged.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

DATA = Path(__file__).resolve().parents[1] / "support" / "data"
COMMANDS = {
    "small": ["--runs", "3", "--steps", "120", "--seed", "4", "--noise", "2.0", "--workers", "2"],
    "large": ["--runs", "1", "--steps", "60", "--mavs", "64", "--targets", "1024", "--depth", "8"],
}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_gcs_simulate_prints_the_stored_summary(name: str) -> None:
    want = json.loads((DATA / f"simulate_cli_reference_{name}.json").read_text())
    done = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "simulate", "--json", *COMMANDS[name]],
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 1, f"expected one JSON line, got {done.stdout!r}"
    got = json.loads(lines[0])
    assert got == want
    assert 0.0 < got["g"] < 1.0
