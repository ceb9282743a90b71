"""Failsafes and the fence over the wire: each triggers when its stream stops (PX4 names and behaviour)."""

from __future__ import annotations

import math

import pytest
from emulator_harness import AGILE, emulator_config, flying

from sim_vehicles.testing import (
    HOLD_MODE,
    OFFBOARD_MODE,
    RTL_MODE,
    MavClient,
    local_setpoint,
    stream_until,
    take_off,
)

pytestmark = pytest.mark.e2e

# x5, not x10: the offboard-loss timeout is what these tests are about, and the client streams on the wall
# clock, so its 5 simulated seconds must be 1 s of wall time -- 10x the stalls of a busy machine.
SPEEDUP = 5.0
EMULATOR = {
    **AGILE,
    "land_speed": 4.0,
    "offboard_loss_timeout": 5.0,
    "datalink_loss_timeout": 10,
    "rtl_return_altitude": 0.0,
    "battery_flight_time": 300.0,
    "fence_margin": 20.0,
}
DO_SET_MODE = 176


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("failsafes")
    client = MavClient()
    with flying(tmp, client, emulator_config(tmp, EMULATOR), SPEEDUP, 3) as proc:
        yield proc, client
    client.close()


def enter_offboard(client: MavClient, sysid: int, goal, also=None) -> None:
    """Stream setpoints to ``goal`` (north, east, down), switch to OFFBOARD, stream until there."""

    def make():
        return local_setpoint(client, sysid, *goal)

    def arrived():
        p = client.latest("LOCAL_POSITION_NED", sysid)
        return math.dist(goal, (p.x, p.y, p.z)) < 1.0

    mark = client.mark()
    stream_until(client, sysid, make, lambda: client.received > mark + 10, timeout=30, also=also)
    client.send(sysid, make())
    assert client.command(sysid, DO_SET_MODE, 1, 6, 0) == 0
    stream_until(client, sysid, make, arrived, timeout=60, also=also)


def sim_ms(client: MavClient, sysid: int) -> int:
    return client.latest("GLOBAL_POSITION_INT", sysid).time_boot_ms


def test_setpoint_outside_the_fence_is_refused_and_the_vehicle_holds(fleet):
    _, client = fleet
    take_off(client, 1, 15.0)
    start = client.latest("LOCAL_POSITION_NED", 1)
    enter_offboard(client, 1, (start.x + 20.0, start.y, -15.0))
    mark = client.mark()
    # the region is 400 m with a 20 m margin: 500 m north is outside
    client.send(1, local_setpoint(client, 1, 500.0, start.y, -15.0))
    text = client.wait("STATUSTEXT", 1, pred=lambda m: "Geofence" in m.text, after=mark, timeout=30)
    assert text.severity <= 2
    client.wait("HEARTBEAT", 1, pred=lambda m: m.custom_mode == HOLD_MODE, after=mark, timeout=30)
    held = client.latest("LOCAL_POSITION_NED", 1)
    client.pump(0.5)
    now = client.latest("LOCAL_POSITION_NED", 1)
    assert math.dist((held.x, held.y), (now.x, now.y)) < 1.0 and now.x < 300.0
    # above the ceiling (1.25 x the root altitude of 200 m = 250 m) is refused too
    assert client.command(1, 22, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 300.0) == 2


def test_offboard_stream_lost_holds_after_com_of_loss_t(fleet):
    _, client = fleet
    start = client.latest("LOCAL_POSITION_NED", 1)
    if start.z > -10:
        take_off(client, 1, 15.0)
    goal = (start.x - 20.0, start.y + 10.0, -18.0)
    enter_offboard(client, 1, goal)

    def offboard_seen():
        return client.latest("HEARTBEAT", 1).custom_mode == OFFBOARD_MODE

    stream_until(client, 1, lambda: local_setpoint(client, 1, *goal), offboard_seen, timeout=30)
    client.send(1, local_setpoint(client, 1, *goal))  # the last setpoint: the stream stops here
    client.pump(0.0)
    t_stop = client.last("GLOBAL_POSITION_INT", 1).time_boot_ms  # at most one report (0.2 s) old
    mark = client.mark()
    client.wait("HEARTBEAT", 1, pred=lambda m: m.custom_mode == HOLD_MODE, after=mark, timeout=30)
    elapsed = (sim_ms(client, 1) - t_stop) / 1000.0
    assert 5.0 <= elapsed <= 5.0 + 2.5, "COM_OF_LOSS_T is 5 s (then up to a heartbeat period to see it)"
    assert any("offboard lost" in t for t in client.statustexts(1, mark))


def test_datalink_lost_returns_home_and_lands(fleet):
    _, client = fleet
    home = client.latest("HOME_POSITION", 2)
    take_off(client, 2, 12.0)  # no GCS heard yet: no datalink failsafe (as on PX4)
    enter_offboard(client, 2, (home.x + 30.0, home.y - 30.0, -12.0), also=lambda: client.heartbeat(2))
    # stop both the setpoints and the GCS heartbeat: HOLD after 5 s, then NAV_DLL_ACT = RTL after 10 s
    mark = client.mark()
    client.wait("HEARTBEAT", 2, pred=lambda m: m.custom_mode == RTL_MODE, after=mark, timeout=30)
    assert any("data link lost" in t for t in client.statustexts(2, mark))
    client.wait(
        "HEARTBEAT", 2, pred=lambda m: not m.base_mode & 128, after=mark, timeout=60
    )  # landed, disarmed
    pos = client.latest("LOCAL_POSITION_NED", 2)
    assert math.dist((pos.x, pos.y), (home.x, home.y)) < 1.5 and pos.z > -0.1
    assert client.latest("EXTENDED_SYS_STATE", 2).landed_state == 1  # MAV_LANDED_STATE_ON_GROUND


def test_low_battery_returns_and_then_refuses_to_arm(fleet):
    _, client = fleet
    # BAT_LOW_THR 0.99: a full battery falls below it after 3 s of flight (battery_flight_time 300 s)
    client.send(3, client.mav.param_set_encode(3, 1, b"BAT_LOW_THR", 0.99, 9))
    assert client.wait(
        "PARAM_VALUE", 3, pred=lambda m: m.param_id == "BAT_LOW_THR"
    ).param_value == pytest.approx(0.99)
    mark = client.mark()
    assert client.command(3, 400, 1) == 0
    assert client.command(3, 22, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 40.0) == 0
    client.wait("HEARTBEAT", 3, pred=lambda m: m.custom_mode == RTL_MODE, after=mark, timeout=30)
    assert any("battery low" in t for t in client.statustexts(3, mark))
    battery = client.latest("BATTERY_STATUS", 3)
    assert battery.battery_remaining <= 99 and battery.charge_state == 2  # MAV_BATTERY_CHARGE_STATE_LOW
    client.wait("HEARTBEAT", 3, pred=lambda m: not m.base_mode & 128, after=mark, timeout=60)
    assert not client.latest("SYS_STATUS", 3).onboard_control_sensors_health & 0x10000000  # prearm fails
    mark = client.mark()
    assert client.command(3, 400, 1) == 2  # MAV_RESULT_DENIED
    assert any("battery" in t for t in client.statustexts(3, mark))
