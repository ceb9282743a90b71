"""End to end: the demo mission against autopilots we did not write (emulated dialects of behaviour).

Real processes on loopback: ``gcs serve`` with its defaults (flavour ``auto``, the clock estimated)
against ``sim_vehicles spawn --autopilot px4|ardupilot|generic``.  In each: exit 0, no spurious
reboot, the clock estimate within 10 % of the true speed, every vehicle down and disarmed (ground
truth).  Then the take-off guard against a generic autopilot that reads param 7 as relative while
the GCS is told it is PX4 -- the climb the issue saw go 60 m through the ceiling.  The flights in real
time (MAVSDK-server vehicles) are in test_openworld_realtime_e2e.py.
"""

from __future__ import annotations

import re

import pytest
from openworld_harness import (
    assert_clean_flight,
    fly_emulated,
    fly_emulated_with_rogue,
    fly_with_monitor,
)
from serve_harness import DEMO

pytestmark = pytest.mark.e2e


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot", "generic"])
def test_demo_mission_at_speedup_5(tmp_path, autopilot):
    f = fly_emulated(tmp_path, autopilot, 5, 3)
    assert_clean_flight(f, 5.0)
    expected = {"px4": "flavour px4", "ardupilot": "flavour ardupilot", "generic": "flavour generic"}[
        autopilot
    ]
    assert expected in f.gcs_log  # auto chose it, and said so (with why)


def test_guard_stops_a_generic_autopilot_reading_param7_as_relative(tmp_path):
    # The GCS is told it is PX4, so NAV_TAKEOFF carries 498-506 m AMSL; the vehicle reads it as above home.
    # Climbing at 3 m/s (PX4's default MPC_Z_VEL_MAX_UP; the demo's 8 m/s would add a vehicle second of
    # reaction at x5 under load to the 2 m allowed below).
    config = tmp_path / "climb3.toml"
    config.write_text(
        re.sub(r"^max_speed_up = .*$", "max_speed_up = 3.0", DEMO.read_text(), count=1, flags=re.MULTILINE)
    )
    f = fly_emulated(tmp_path, "generic", 5, 1, "--flavour", "px4", config=config)
    guarded = f.gcs.records("takeoff_guard")
    assert {r["sysid"] for r in guarded} == {1, 2, 3}, f.explain()
    ceiling = 120.0
    assert f.top_altitude() <= ceiling + 5.0  # the whole flight, from ground truth
    top = f.top_before_offboard()
    # Each stopped near its take-off limit (10 m + 4 m per layer + 5 m): the guard checks every 50 ms and the
    # HOLD takes a round trip and the vehicle's braking; 4 m is a vehicle second at 3 m/s plus braking.
    for slot, sysid in enumerate((1, 2, 3)):
        assert top[sysid] <= 10.0 + 4.0 * slot + 5.0 + 4.0, top
    assert f.code == 0, f.explain()
    assert f.all_down_and_disarmed()


def test_a_rogue_sysid_with_a_50x_clock_leaves_the_timeouts_alone(tmp_path):
    f, sent = fly_emulated_with_rogue(tmp_path, "px4", 5, 2)
    assert sent > 20
    assert_clean_flight(f, 5.0)  # the clock at the start and the end of the mission: the fleet's 5x, not 50x
    clock = f.summary["vehicle_clock"]
    assert set(clock["rates"]) == {"1", "2", "3"}  # the mission follows only the vehicles it flies


def test_mavsdk_adapter_on_the_one_udp_port(tmp_path):
    # No second --out: MAVSDK is fed from the GCS's own link (raw connection) and sends through it.
    f = fly_emulated(tmp_path, "px4", 10, 2, "--adapter", "mavsdk")
    assert_clean_flight(f, 10.0)
    assert f.gcs.records("vehicles")[0]["adapters"] == {"1": "mavsdk", "2": "mavsdk", "3": "mavsdk"}
    assert "OFFBOARD" in {
        v["mode"] for r in f.ticks for v in r["vehicles"]
    }  # MAVSDK's Offboard flew the plan
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tmp_path / "mission.tlog"))
    from_mavsdk = 0
    while (m := conn.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        from_mavsdk += m.get_srcSystem() == 245  # MAVSDK's own sysid, through our socket and our tlog
    assert from_mavsdk > 50


def test_forward_mirrors_to_a_monitor_and_passes_only_its_reads(tmp_path):
    f, mon = fly_with_monitor(tmp_path, 5, 2)
    assert_clean_flight(f, 5.0)  # the monitor's LAND and disarm never reached the vehicles
    assert mon.heard["HEARTBEAT"] >= {1, 2, 3} and mon.heard["GLOBAL_POSITION_INT"] >= {1, 2, 3}
    assert "MPC_XY_VEL_MAX" in mon.param_values  # its read request went through and the answer came back
    fwd = f.summary["forward"]
    assert fwd["passed"] >= 1 and fwd["to_monitors"] > 100
    assert {"HEARTBEAT", "COMMAND_LONG:176", "COMMAND_LONG:400"} <= set(fwd["refused"]), fwd
