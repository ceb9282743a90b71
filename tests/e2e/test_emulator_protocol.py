"""Parameters, missions, message intervals, REQUEST_MESSAGE and MAVLink 1 clients, over loopback UDP."""

from __future__ import annotations

import struct

import pytest

from gcs.config import DEFAULT_CONFIG
from sim_vehicles import px4
from sim_vehicles.testing import MavClient, spawn_fleet

pytestmark = pytest.mark.e2e

SET_INTERVAL, REQUEST_MESSAGE = 511, 512
ATTITUDE, AUTOPILOT_VERSION = 30, 148


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("protocol")
    client = MavClient()
    # the paper's setup (the live default is the small demo field): its 2048 m root sets GF_MAX_VER_DIST
    with spawn_fleet(
        "--out", client.out, "--config", str(DEFAULT_CONFIG), "--speedup", "5", tmp=tmp, count=2
    ) as proc:
        client.wait_heartbeats({1, 2})
        yield proc, client
    client.close()


def params_of(client: MavClient, sysid: int) -> dict[str, object]:
    mark = client.mark()
    client.send(sysid, client.mav.param_request_list_encode(sysid, 1))
    seen: dict[str, object] = {}
    while len(seen) < len(px4.PARAMS):
        m = client.wait("PARAM_VALUE", sysid, pred=lambda m: m.param_id not in seen, after=mark, timeout=30)
        seen[m.param_id] = m
    return seen


def test_param_list_has_px4_names_types_and_count(fleet):
    _, client = fleet
    seen = params_of(client, 1)
    assert set(seen) == {p.name for p in px4.PARAMS}
    for name in ("COM_OF_LOSS_T", "COM_DL_LOSS_T", "NAV_DLL_ACT", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP",
                 "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST"):  # fmt: skip
        assert name in seen
    m = seen["COM_DL_LOSS_T"]
    assert m.param_type == 6 and m.param_count == len(px4.PARAMS)  # MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 10, "PX4 encodes integers bytewise"
    assert seen["MPC_XY_VEL_MAX"].param_type == 9 and seen["MPC_XY_VEL_MAX"].param_value == pytest.approx(
        12.0
    )
    assert seen["MAV_SYS_ID"].param_value == struct.unpack("<f", struct.pack("<i", 1))[0]
    assert seen["GF_MAX_VER_DIST"].param_value == pytest.approx(1.25 * 2048.0)  # paper: root altitude 2048 m


def test_param_set_and_read_back_and_refusals(fleet):
    _, client = fleet
    client.send(2, client.mav.param_set_encode(2, 1, b"MPC_XY_VEL_MAX", 7.5, 9))
    assert client.wait("PARAM_VALUE", 2, pred=lambda m: m.param_id == "MPC_XY_VEL_MAX").param_value == 7.5
    as_float = struct.unpack("<f", struct.pack("<i", 3))[0]
    client.send(2, client.mav.param_set_encode(2, 1, b"NAV_DLL_ACT", as_float, 6))
    mark = client.mark()
    client.send(2, client.mav.param_request_read_encode(2, 1, b"NAV_DLL_ACT", -1))
    got = client.wait("PARAM_VALUE", 2, pred=lambda m: m.param_id == "NAV_DLL_ACT", after=mark)
    assert struct.unpack("<i", struct.pack("<f", got.param_value))[0] == 3
    # out of range: refused, the value in force is echoed, and a STATUSTEXT says why
    mark = client.mark()
    client.send(2, client.mav.param_set_encode(2, 1, b"MPC_XY_VEL_MAX", -4.0, 9))
    got = client.wait("PARAM_VALUE", 2, pred=lambda m: m.param_id == "MPC_XY_VEL_MAX", after=mark)
    assert got.param_value == 7.5
    assert (
        "-4 refused"
        in client.wait("STATUSTEXT", 2, pred=lambda m: "MPC_XY_VEL_MAX" in m.text, after=mark).text
    )
    # by index
    mark = client.mark()
    client.send(2, client.mav.param_request_read_encode(2, 1, b"", 0))
    assert client.wait("PARAM_VALUE", 2, after=mark).param_id == px4.PARAMS[0].name
    # unknown name: STATUSTEXT, no PARAM_VALUE
    mark = client.mark()
    client.send(2, client.mav.param_request_read_encode(2, 1, b"NO_SUCH_PARAM", -1))
    assert "NO_SUCH_PARAM" in client.wait("STATUSTEXT", 2, after=mark).text
    # vehicle 1 kept its own value
    client.send(1, client.mav.param_request_read_encode(1, 1, b"MPC_XY_VEL_MAX", -1))
    assert client.wait("PARAM_VALUE", 1, pred=lambda m: m.param_id == "MPC_XY_VEL_MAX").param_value == 12.0


def test_mission_list_is_empty(fleet):
    _, client = fleet
    mark = client.mark()
    client.send(1, client.mav.mission_request_list_encode(1, 1, 0))
    count = client.wait("MISSION_COUNT", 1, after=mark)
    assert count.count == 0 and (count.target_system, count.target_component) == (255, 190)
    client.send(1, client.mav.mission_clear_all_encode(1, 1, 0))
    assert client.wait("MISSION_ACK", 1, after=mark).type == 0


def test_request_message_autopilot_version_unique_uid(fleet):
    _, client = fleet
    uids = set()
    for sysid in (1, 2):
        mark = client.mark()
        assert client.command(sysid, REQUEST_MESSAGE, AUTOPILOT_VERSION) == 0
        v = client.wait("AUTOPILOT_VERSION", sysid, after=mark)
        assert v.capabilities & 8192 and v.capabilities & 16  # MAVLINK2, PARAM_ENCODE_BYTEWISE
        assert v.flight_sw_version >> 24 == 1
        uids.add(v.uid)
    assert len(uids) == 2 and 0 not in uids
    assert client.command(1, REQUEST_MESSAGE, 12345) == 3  # nothing to produce: UNSUPPORTED


def _attitude_times(client: MavClient, after: int) -> list[int]:
    """time_boot_ms (simulated) of vehicle 1's ATTITUDE messages received after ``after``."""
    return [
        m.time_boot_ms
        for n, m in client.inbox
        if n > after and m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1
    ]


def _sim_rate(client: MavClient, seconds: float, what: str) -> float:
    """Vehicle 1's ATTITUDE rate in simulated Hz over the next ``seconds`` simulated seconds (+ one to settle)."""
    start = client.latest("GLOBAL_POSITION_INT", 1).time_boot_ms + 1000  # one simulated second to take effect
    end = start + seconds * 1000
    mark = client.mark()
    client.wait("GLOBAL_POSITION_INT", 1, pred=lambda m: m.time_boot_ms > end + 500, after=mark, timeout=120)
    times = [t for t in _attitude_times(client, mark) if start <= t < end]
    return len(times) / seconds


def test_set_message_interval_changes_and_stops_a_stream(fleet):
    """Rates are simulated Hz: counted against the vehicle's own time_boot_ms, whatever the machine's load."""
    _, client = fleet
    assert client.command(1, SET_INTERVAL, ATTITUDE, 1_000_000) == 0  # 1 Hz simulated
    assert 0.7 <= _sim_rate(client, 10.0, "1 Hz") <= 1.3
    assert client.command(1, SET_INTERVAL, ATTITUDE, -1) == 0
    assert _sim_rate(client, 5.0, "disabled") == 0.0, "disabled"
    assert client.command(1, SET_INTERVAL, ATTITUDE, 0) == 0  # back to the default (10 Hz)
    assert _sim_rate(client, 5.0, "default") >= 8.0
    assert client.command(1, SET_INTERVAL, 4242, 100_000) == 3


def test_timesync_answers_with_simulated_clock(fleet):
    _, client = fleet
    mark = client.mark()
    client.send(1, client.mav.timesync_encode(0, 123456789))
    reply = client.wait("TIMESYNC", 1, pred=lambda m: m.ts1 == 123456789, after=mark)
    boot_ms = client.latest("GLOBAL_POSITION_INT", 1).time_boot_ms
    assert abs(reply.tc1 / 1e6 - boot_ms) < 2000


def test_mavlink1_client_is_understood(fleet):
    proc, _ = fleet
    old = MavClient(sysid=250, mavlink1=True)
    try:
        old.addr[1] = ("127.0.0.1", proc.ports[1])
        old.heartbeat(1)
        mark = old.mark()
        old.send(
            1, old.mav.command_long_encode(1, 1, REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        )
        assert old.wait("COMMAND_ACK", 1, after=mark).result == 0
        assert old.raw_first_byte[1] == 0xFD, "answers in MAVLink 2"
        assert old.wait("AUTOPILOT_VERSION", 1, after=mark).get_srcComponent() == 1
    finally:
        old.close()
