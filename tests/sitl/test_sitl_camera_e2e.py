"""Real vehicles, virtual targets: ArduCopter SITL flies, ``sim_vehicles camera`` sees for it, the GCS plans on it.

Three ArduCopter 4.0.7 SITL; the companion camera on each one's SERIAL1 (asking for positions there as a
companion computer would) sends each vehicle's detections from MAV_COMP_ID_CAMERA to the GCS's UDP port,
while the GCS flies them over TCP with the embedded default.  The mission must exit 0 with detections in
every step from every vehicle whose footprint held a target (ground truth), and meet the layer's bar
(sitl_flight.check_flight; this is its flight at --speedup 3); ``gcs evaluate`` on the camera's truth
log must give g within 0.1 of the mission's believed g and within 0.1 of ``gcs simulate`` with the
SITL's speeds and measured approach time (the transit step model of the embedded default) and the same
seed.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys

import numpy as np
import pytest
from procs import read_until, stop_process
from serve_harness import ENV
from sitl_flight import SitlFlight, check_flight, gcs_process
from sitl_harness import sitls

pytestmark = pytest.mark.sitl


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def gcs_json(*args: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args, "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        env=ENV,
        check=True,
    )
    return json.loads(out.stdout)


def test_three_sitl_with_the_companion_camera_plan_on_detections_and_score_from_truth(tmp_path):
    logs, truth, port = tmp_path / "logs", tmp_path / "truth.jsonl", free_udp_port()
    with sitls(3, "4.0.7", speedup=3) as fleet:  # (the flight at 3x of the layer: the clock checked there)
        links = [a for s in fleet for a in ("--tcp", f"127.0.0.1:{s.port}")] + ["--udp", f"127.0.0.1:{port}"]
        with gcs_process(logs, links) as gcs:
            cmd = [
                sys.executable,
                "-m",
                "sim_vehicles.cli",
                "camera",
                "--out",
                f"127.0.0.1:{port}",
                "--truth-log",
                str(truth),
                *(a for s in fleet for a in ("--tcp", f"127.0.0.1:{s.serial1}")),
            ]
            camera = subprocess.Popen(
                cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV
            )
            lines: list[str] = []
            try:
                read_until(camera, "camera: ready", "the camera to start", lines, timeout=60)
                code = gcs.wait(600)
            finally:
                stop_process(camera, 15, signal.SIGINT)
            flight = SitlFlight(code, logs, gcs, fleet)
            check_flight(flight)
            rest = camera.stdout.read()
            assert camera.returncode == 0, "".join(lines) + rest
            assert "camera: stopped" in rest  # Ctrl-C: counters said, truth log closed
    summary = flight.summary
    steps = flight.records("step")
    sources = summary["detection_sources"]
    assert set(sources) == {"1", "2", "3"} and all(set(c) == {"100"} for c in sources.values()), sources
    assert all(any(link.startswith("udp") for link in c["100"]["links"]) for c in sources.values()), sources
    # every step: a detection from every vehicle whose footprint held a true target at the step's instant
    ticks = [json.loads(x) for x in truth.read_text().splitlines()[1:]]
    t = np.array([r["t"] for r in ticks])
    for step in steps:
        tick = ticks[int(np.clip(np.searchsorted(t, step["vehicle_time"]), 0, len(ticks) - 1))]
        xs, ys = np.array(tick["targets"])[:, 0], np.array(tick["targets"])[:, 2]
        for v in tick["vehicles"]:
            x0, y0, x1, y1 = v["footprint"]
            sees = v["pos"][2] > 1.0 and bool(np.any((xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)))
            if sees and v["sysid"] in step["sysids"]:
                got = step["detections_by_vehicle"].get(str(v["sysid"]), 0)
                assert got > 0, f"step {step['step']}: sysid {v['sysid']} saw targets, sent none: {step}"
    evaluated = gcs_json("evaluate", "--truth", str(truth), "--mission", str(logs / "mission.jsonl"))
    g_truth, g_believed = evaluated["steps"]["g"], summary["believed_g"]
    assert abs(g_truth - g_believed) <= 0.1, (g_truth, g_believed)
    twin = gcs_json(
        "simulate", "--runs", "20", "--vehicle-model", "transit", "--config", str(_default_config())
    )
    assert abs(twin["g"] - g_truth) <= 0.1, (twin["g"], g_truth)


def _default_config():
    from vehicles.core.config import LIVE_DEFAULT_CONFIG

    return LIVE_DEFAULT_CONFIG
