"""``gcs demo`` (the README's main command): fleet and GCS on loopback, summary with g from ground truth."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.e2e


def test_demo_flies_and_reports_g_from_ground_truth_and_offline(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "demo",
            "--steps",
            "2",
            "--speedup",
            "10",
            "--status",
            "off",
            "--json",
            "--log-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)  # exactly one JSON object on stdout
    assert report["code"] == 0 and report["emulator_exit"] == 0
    assert report["ground_truth"]["steps"]["count"] == 2 and 0 <= report["ground_truth"]["steps"]["g"] <= 1
    assert 0 <= report["simulate"]["g"] <= 1
    for name in ("mission.tlog", "mission.jsonl", "truth.jsonl", "summary.json", "emulator.log"):
        assert (tmp_path / name).stat().st_size > 0, name
