"""``gcs evaluate`` on a hand-made truth log whose scores are worked out by hand."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from gcs.config import load_config
from gcs.evaluate import evaluate, read_truth, vehicle_depth
from vehicles.core.config import CONFIG_DIR

pytestmark = pytest.mark.e2e

DEMO = CONFIG_DIR / "demo.toml"  # eps = 4, z0 = 12.99 m, alpha = 0.5, region 360 m


def _vehicle(
    z: float, x: float = 180.0, y: float = 180.0, mode: str = "OFFBOARD", armed: bool = True
) -> dict:
    half = z * 3**0.5  # tan(60 deg): fov 120
    return {
        "sysid": 1,
        "pos": [x, y, z],
        "footprint": [x - half, y - half, x + half, y + half],
        "armed": armed,
        "mode": mode,
    }


def _write(path, vehicles_per_tick):
    targets = [[22.0, 0.0, 22.0, 0.0], [300.0, 0.0, 300.0, 0.0]]  # (x, vx, y, vy)
    lines = [{"header": {"speedup": 1, "seed": 0, "targets": 2, "sysids": [1]}}]
    for i, veh in enumerate(vehicles_per_tick):
        lines.append({"tick": i, "t": float(i), "targets": targets, "vehicles": [veh]})
    path.write_text("\n".join(json.dumps(x) for x in lines) + "\n")


@pytest.fixture
def truth(tmp_path):
    p = tmp_path / "truth.jsonl"
    _write(
        p,
        [
            _vehicle(0.0, mode="HOLD", armed=False),  # on the ground: sees nothing, costs nothing
            _vehicle(104.0 + 8.0),  # the root (slot 2, 8 m above it): both targets, resolution 1/8
            _vehicle(13.0, x=22.5, y=22.5),  # a leaf over target 0: resolution 1
            _vehicle(0.0, mode="LAND"),
        ],
    )
    return p


def test_scores_at_the_observation_instants_are_the_hand_computed_ones(truth):
    cfg = load_config(DEMO)
    r = evaluate(read_truth(truth), cfg, step_times=[1.0, 2.0])
    s = r["steps"]
    assert s["count"] == 2
    assert s["upsilon"] == 3  # 2 at the root + 1 at the leaf
    assert s["psi"] == pytest.approx(2 / 8 + 1)
    assert s["g"] == pytest.approx((0.5 * 3 + 0.5 * 1.25) / (2 * 2))
    assert s["cost"] == 3  # eps - d: 3 at the root, 0 at a leaf
    assert r["time_average"]["ticks"] == 2 and r["time_average"]["g"] == pytest.approx(s["g"])


def test_altitude_maps_to_the_nearest_level_on_the_log_scale():
    import numpy as np

    z0 = 13.0
    assert vehicle_depth(np.array([13.0, 17.0, 26.0, 30.0, 104.0, 112.0, 500.0]), 4, z0).tolist() == [
        4,
        4,
        3,
        3,
        1,
        1,
        1,
    ]


def test_cli_reads_the_mission_log_for_config_and_instants(truth, tmp_path):
    cfg = load_config(DEMO)
    mission = tmp_path / "mission.jsonl"
    mission.write_text(
        "\n".join(
            json.dumps(x)
            for x in [
                {"kind": "start", "config": cfg.model_dump(mode="json")},
                {"kind": "step", "step": 0, "vehicle_time": 1.0},
                {"kind": "step", "step": 1, "vehicle_time": 2.0},
                '{"kind": "step", "step": 2, "vehicle_ti',  # a torn last line (crash mid-write) is skipped
            ][:-1]
        )
        + '\n{"kind": "step", "ste\n'
    )
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "evaluate",
            "--truth",
            str(truth),
            "--mission",
            str(mission),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=180,
        check=True,
    )
    r = json.loads(out.stdout)
    assert r["steps"]["count"] == 2 and r["steps"]["g"] == pytest.approx(0.53125)


def test_not_a_truth_log_is_refused_with_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"hello": 1}\n')
    out = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "evaluate", "--truth", str(bad)],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert out.returncode == 2
    assert "not a sim_vehicles truth log" in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
