"""Camera detections over the wire (TARGET_RELATIVE, project dialect) against the truth log."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from emulator_harness import emulator_config, flying

from sim_vehicles.camera import CameraModel, detect, footprint
from sim_vehicles.testing import MavClient

pytestmark = pytest.mark.e2e

EMULATOR = {"telemetry_hz": 2.0, "detection_hz": 4.0, "max_speed_up": 40.0, "max_accel_z": 20.0}
TARGETS = {"count": 5, "speed": 3.0}


def test_detections_match_the_truth_log(tmp_path):
    """From 150 m the 300 m footprint holds some of the 5 targets; every report must be exact."""
    client = MavClient()
    truth = tmp_path / "truth.jsonl"
    cfg = emulator_config(tmp_path, EMULATOR, TARGETS)
    with flying(tmp_path, client, cfg, 10, 1, "--truth-log", str(truth), "--seed", "3") as proc:
        assert client.command(1, 400, 1) == 0
        assert client.command(1, 22, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 150.0) == 0
        client.wait("GLOBAL_POSITION_INT", 1, pred=lambda m: m.relative_alt > 149_000, timeout=60)
        mark = client.mark()
        client.wait("TARGET_RELATIVE", 1, after=mark)
        # ~20 simulated seconds of camera frames
        t_end = client.latest("GLOBAL_POSITION_INT", 1).time_boot_ms + 20_000
        client.wait("GLOBAL_POSITION_INT", 1, pred=lambda m: m.time_boot_ms > t_end, after=mark, timeout=120)
        proc.stop()
    # the fleet has exited: whatever it sent is in our socket's buffer (a tick's detections follow its
    # telemetry, so the last frame may still be there); read it all, so no frame is checked half-received
    while True:
        before = client.received
        client.pump(0.0)
        if client.received == before:
            break
    client.close()
    reports = [m for n, m in client.inbox if n > mark and m.get_type() == "TARGET_RELATIVE"]
    assert len(reports) > 20

    lines = [json.loads(x) for x in truth.read_text().splitlines()]
    header, ticks = lines[0]["header"], {row["tick"]: row for row in lines[1:]}
    dt = 1.0 / header["world_hz"]
    frames: dict[int, set[int]] = {}
    for m in reports:
        assert m.frame == 0 and m.type == 3  # TARGET_OBS_FRAME_LOCAL_NED, LANDING_TARGET_TYPE_VISION_OTHER
        assert list(m.pos_std) == [0.0, 0.0, 0.0]  # sensor.noise = 0
        tick = round((m.timestamp / 1e6 - header["epoch0"]) / dt)
        row = ticks[tick]
        x, _, y, _ = row["targets"][m.id]
        assert (m.y, m.x, m.z) == pytest.approx((x, y, 0.0), abs=2e-3)  # east, north, down
        frames.setdefault(tick, set()).add(m.id)
    # every camera frame in that window reported exactly the targets inside the footprint
    window = [t for t in range(min(frames), max(frames) + 1) if "detected" in ticks[t]["vehicles"][0]]
    assert len(window) > 20
    for tick in window:
        v = ticks[tick]["vehicles"][0]
        x0, y0, x1, y1 = v["footprint"]
        assert v["footprint"] == pytest.approx(footprint(90.0, *v["pos"]), abs=1e-2)
        inside = {
            j for j, (x, _, y, _) in enumerate(ticks[tick]["targets"]) if x0 <= x <= x1 and y0 <= y <= y1
        }
        assert frames.get(tick, set()) == inside == set(v["detected"])


def test_camera_statistics():
    """The pure camera: noise of std sqrt(u), misses and false positives at their configured rates."""
    rng = np.random.default_rng(1)
    model = CameraModel(fov_deg=90.0, noise=4.0, miss_probability=0.25, false_positive_rate=0.5)
    targets = np.array([[100.0 + 10 * j, 0.0, 100.0, 0.0] for j in range(8)])
    pos = np.array([130.0, 100.0, 50.0])  # footprint [80, 180] x [50, 150]: all 8 targets inside
    errors, hits, fps, frames = [], 0, 0, 2000
    for _ in range(frames):
        for d in detect(model, pos, targets, rng):
            if d.false_positive:
                fps += 1
                assert 80.0 <= d.x <= 180.0 and 50.0 <= d.y <= 150.0
            else:
                hits += 1
                errors.append((d.x - targets[d.target, 0], d.y - targets[d.target, 2]))
                assert d.std == 2.0
    errors = np.array(errors)
    assert errors.std(axis=0) == pytest.approx([2.0, 2.0], rel=0.05)
    assert hits / (8 * frames) == pytest.approx(0.75, abs=0.02)
    assert fps / frames == pytest.approx(0.5, abs=0.04)
    assert detect(model, np.array([130.0, 100.0, 0.0]), targets, rng) == [], "on the ground it sees nothing"


def test_footprint_grows_with_altitude():
    assert footprint(90.0, 10.0, 20.0, 50.0) == pytest.approx((-40.0, -30.0, 60.0, 70.0))
    x0, _, x1, _ = footprint(60.0, 0.0, 0.0, 100.0)
    assert x1 - x0 == pytest.approx(2 * 100 * math.tan(math.radians(30)))
