"""End to end: ``gcs serve`` flies an emulated 3-vehicle fleet (``sim_vehicles spawn``) over loopback UDP.

One mission (module fixture) is flown once and examined from every side: the exit status, the
emulator's ground truth (take-off, nodes, separation, landing), the tlog read back with pymavlink,
the mission log, and g from ground truth against ``gcs simulate``.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from pymavlink import mavutil
from serve_harness import DEMO, fleet, gcs_serve, min_separation, read_truth, run_json

from gcs.config import load_config
from gcs.mission.deconflict import slot_offsets

pytestmark = pytest.mark.e2e

STEPS = 6
SPEEDUP = "10"


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    d = tmp_path_factory.mktemp("mission")
    with gcs_serve(d, "--steps", str(STEPS)) as gcs:
        with fleet(
            "--count",
            "3",
            "--speedup",
            SPEEDUP,
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(d / "truth.jsonl"),
        ):
            code = gcs.wait(timeout=300)
    return gcs, code, d


def test_mission_takes_off_flies_lands_and_exits_0(mission):
    gcs, code, d = mission
    assert code == 0, gcs.stdout + gcs.stderr[-3000:]
    assert "all vehicles down and disarmed" in gcs.stdout
    end = gcs.records("end")[-1]
    assert end["code"] == 0 and end["summary"]["steps"] == STEPS and end["summary"]["lost"] == []
    _, ticks = read_truth(d / "truth.jsonl")
    top = max(max(v["pos"][2] for v in r["vehicles"]) for r in ticks)
    cfg = load_config(DEMO)
    assert top > 0.9 * cfg.tree_geometry().altitude[0]  # they went up to the root
    last = ticks[-1]["vehicles"]
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in last)  # and came down, disarmed
    assert {v["mode"] for r in ticks for v in r["vehicles"]} >= {"OFFBOARD", "LAND"}


def test_vehicles_were_at_their_planned_nodes_when_observing(mission):
    gcs, _, _ = mission
    cfg = load_config(DEMO)
    tree = cfg.tree_geometry()
    off = slot_offsets(3, cfg.gcs.spread_m, cfg.gcs.vertical_spacing_m)
    steps = gcs.records("step")
    assert len(steps) == STEPS
    for prev, cur in itertools.pairwise(steps):
        assert cur["nodes"] == prev["next_nodes"]  # the planner's decision is what was flown next
    for rec in steps:
        for slot, (sysid, node) in enumerate(zip(rec["sysids"], rec["nodes"])):
            want = tree.centre[node] + off[slot]
            got = np.array(rec["positions"][str(sysid)])
            assert np.linalg.norm(got - want) < cfg.gcs.arrive_tolerance_m + 1.0, (rec["step"], sysid)


def test_no_two_vehicles_ever_closer_than_the_separation(mission):
    _, _, d = mission
    _, ticks = read_truth(d / "truth.jsonl")
    assert min_separation(ticks) >= load_config(DEMO).gcs.separation_m


def test_tlog_opens_with_pymavlink_and_holds_the_setpoints(mission):
    _gcs, _, d = mission
    conn = mavutil.mavlink_connection(str(d / "mission.tlog"))
    setpoints: dict[int, int] = {}
    stamps: dict[int, list[float]] = {}
    heartbeats_from = set()
    boots: dict[int, list[tuple[float, float]]] = {}  # (wall when logged, the vehicle's own time)
    while (m := conn.recv_match()) is not None:
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.get_srcSystem() == 255:
            setpoints[m.target_system] = setpoints.get(m.target_system, 0) + 1
            stamps.setdefault(m.target_system, []).append(m._timestamp)
            assert m.coordinate_frame == 1 and m.type_mask & 0b111 == 0  # LOCAL_NED, position used
            assert -125.0 < m.z < 0.0  # NED: up is negative, never above the ceiling
        elif m.get_type() == "HEARTBEAT":
            heartbeats_from.add(m.get_srcSystem())
        elif m.get_type() == "GLOBAL_POSITION_INT":
            boots.setdefault(m.get_srcSystem(), []).append((m._timestamp, m.time_boot_ms / 1000.0))
    assert set(setpoints) == {1, 2, 3}
    sent = json.loads((d / "summary.json").read_text())["link"]["tx_messages"]
    assert sum(setpoints.values()) > 20 * STEPS and sum(setpoints.values()) < sent
    assert heartbeats_from >= {1, 2, 3, 255}
    # >= 4 Hz in vehicle time for each vehicle: each setpoint placed on the vehicle's own clock (its
    # GLOBAL_POSITION_INT stamps logged around it), so a clock that dilated under load does not fail it
    for sysid, t in stamps.items():
        wall, boot = np.array(boots[sysid]).T
        vehicle_t = np.interp(t, wall, boot)
        assert float(np.median(np.diff(vehicle_t))) <= 0.25, (
            sysid,
            np.percentile(np.diff(vehicle_t), [50, 90]),
        )


def test_g_from_ground_truth_is_reported_and_matches_gcs_simulate(mission):
    gcs, _, d = mission
    live = run_json(
        "evaluate", "--truth", str(d / "truth.jsonl"), "--mission", str(d / "mission.jsonl"), "--json"
    )
    s = live["steps"]
    assert s["count"] == STEPS and 0.0 <= s["g"] <= 1.0 and s["upsilon"] <= 8 * STEPS
    believed = gcs.records("end")[-1]["summary"]["believed_g"]
    offline = run_json("simulate", "--config", str(DEMO), "--steps", str(STEPS), "--runs", "1", "--json")
    # Same config, same seed, same targets' start: the tolerance is argued in docs/guide/evaluate.md.
    assert abs(s["g"] - offline["g"]) <= 0.05, (s["g"], offline["g"])
    assert abs(s["g"] - believed) <= 0.05, (s["g"], believed)
