"""The pymavlink adapter's PX4 and ArduPilot flavours, over UDP against scripted autopilots.

The emulator speaks PX4 only, so the ArduPilot rules (GUIDED before take-off, relative take-off
altitude, copter mode numbers, REQUEST_DATA_STREAM when SET_MESSAGE_INTERVAL is refused) are
checked here against a peer that answers like ArduCopter does.
"""

from __future__ import annotations

import asyncio
import contextlib
import math

import pytest
from mav_peer import Peer, closing_all, settle
from pymavlink.dialects.v20 import common as dialect

from gcs.fleet.adapters.pymavlink_vehicle import ARDUCOPTER, PX4, PymavlinkVehicle
from gcs.fleet.frames import RegionFrame
from gcs.fleet.state import Fleet
from vehicles.geodesy import Origin
from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import Requester
from vehicles.protocols.telemetry_rates import UNREAD_STREAMS

pytestmark = pytest.mark.integration

ORIGIN = Origin(47.397742, 8.545594, 488.0)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20))


@contextlib.asynccontextmanager
async def _vehicle(autopilot: int, refuse_interval: bool):
    """``(veh, got)``: the adapter over loopback to a peer of this autopilot; ``got`` is what the peer received."""
    link = MavLink(dialect, sysid=255)
    await link.open("127.0.0.1", 0)
    fleet = Fleet(link_timeout_s=5)
    link.add_handler(fleet.feed)
    req = Requester(link, timeout_s=1.0, retries=1)  # 20x the worst stall measured under load: never retried
    peer = await Peer(1).open()
    got: list = []

    def on_message(m, addr):
        got.append(m)
        if m.get_type() == "COMMAND_LONG":
            result = dialect.MAV_RESULT_ACCEPTED
            if m.command == 511 and refuse_interval:
                result = dialect.MAV_RESULT_UNSUPPORTED
            peer.send(dialect.MAVLink_command_ack_message(m.command, result, 0, 0, 255, 190), addr)
            if m.command == 512:
                peer.send(
                    dialect.MAVLink_autopilot_version_message(
                        0, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 42, [0] * 18
                    ),
                    addr,
                )

    peer.on_message = on_message
    to = link.local_address
    peer.send(dialect.MAVLink_heartbeat_message(2, autopilot, 1, 0, 3, 3), to)
    lat, lon = int(ORIGIN.lat * 1e7), int(ORIGIN.lon * 1e7)
    peer.send(
        dialect.MAVLink_home_position_message(
            lat, lon, int((ORIGIN.alt + 2.0) * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
        ),
        to,
    )
    assert await settle(lambda: 1 in fleet.vehicles and fleet.vehicles[1].home is not None)
    with closing_all(peer, link):
        yield PymavlinkVehicle(fleet.vehicles[1], RegionFrame(ORIGIN), link, req), got


def _commands(got, command=None):
    return [m for m in got if m.get_type() == "COMMAND_LONG" and (command is None or m.command == command)]


def test_ardupilot_flavour_guided_then_relative_takeoff_and_data_stream_fallback():
    async def body():
        async with _vehicle(dialect.MAV_AUTOPILOT_ARDUPILOTMEGA, refuse_interval=True) as (veh, got):
            assert veh.flavour is ARDUCOPTER
            await veh.prepare(10.0)
            assert await settle(lambda: any(m.get_type() == "REQUEST_DATA_STREAM" for m in got))
            rds = next(m for m in got if m.get_type() == "REQUEST_DATA_STREAM")
            assert rds.req_message_rate == 10 and rds.start_stop == 1
            assert veh.state.uid == 42  # AUTOPILOT_VERSION was requested and read
            await veh.takeoff(20.0)
            modes = _commands(got, 176)
            takeoff = _commands(got, 22)
            assert modes[-1].param2 == 4  # GUIDED
            assert takeoff and takeoff[0].param7 == 20.0  # above home, not AMSL
            assert got.index(modes[-1]) < got.index(takeoff[0])
            await veh.set_mode("land")
            assert _commands(got, 176)[-1].param2 == 9
            veh.state.custom_mode = 4
            assert veh.in_offboard()

    run(body())


def test_px4_flavour_amsl_takeoff_mode_encoding_and_local_setpoints():
    async def body():
        async with _vehicle(dialect.MAV_AUTOPILOT_PX4, refuse_interval=False) as (veh, got):
            assert veh.flavour is PX4
            await veh.prepare(10.0)
            intervals = _commands(got, 511)
            assert {int(m.param1) for m in intervals} >= {33, 32, 245}
            assert not any(m.get_type() == "REQUEST_DATA_STREAM" for m in got)
            assert not any(m.param2 < 0 for m in intervals)  # gcs.unread_streams = "leave": nothing stopped
            await veh.takeoff(15.0)
            t = _commands(got, 22)[0]
            assert abs(t.param7 - (ORIGIN.alt + 2.0 + 15.0)) < 1e-3 and math.isnan(t.param5)
            await veh.set_mode("offboard")
            m = _commands(got, 176)[-1]
            assert (m.param1, m.param2, m.param3) == (1, 6, 0)
            await veh.set_mode("hold")
            m = _commands(got, 176)[-1]
            assert (m.param2, m.param3) == (4, 3)
            veh.state.custom_mode = 6 << 16
            assert veh.in_offboard() and veh.mode_name() == "offboard"
            assert veh.goto((10.0, 20.0, 30.0))  # east, north, up in the region frame
            assert await settle(lambda: any(x.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for x in got))
            sp = next(x for x in got if x.get_type() == "SET_POSITION_TARGET_LOCAL_NED")
            # home is the local origin here (HOME_POSITION x = y = z = 0), 2 m above the region's ground
            assert abs(sp.x - 20.0) < 0.01 and abs(sp.y - 10.0) < 0.01 and abs(sp.z - (-28.0)) < 0.01
            assert sp.coordinate_frame == 1 and sp.type_mask == 0b0000_1111_1111_1000

    run(body())


def test_unread_streams_off_asks_the_vehicle_to_stop_each_of_them():
    async def body():
        async with _vehicle(dialect.MAV_AUTOPILOT_PX4, refuse_interval=False) as (veh, got):
            await veh.prepare(10.0, stop_unread=True)
            intervals = _commands(got, 511)
            stopped = {int(m.param1) for m in intervals if m.param2 == -1}
            assert stopped == set(UNREAD_STREAMS) == {30, 74, 2, 85, 87}
            assert {int(m.param1) for m in intervals if m.param2 > 0} >= {33, 32, 245}  # what it reads stays
            assert not stopped & {33, 32, 245, 1, 24, 242, 0}

    run(body())


def test_unread_streams_are_not_stopped_through_the_data_stream_fallback():
    async def body():
        async with _vehicle(dialect.MAV_AUTOPILOT_ARDUPILOTMEGA, refuse_interval=True) as (veh, got):
            await veh.prepare(
                10.0, stop_unread=True
            )  # SET_MESSAGE_INTERVAL refused: not asked five more times
            assert not any(m.param2 == -1 for m in _commands(got, 511))

    run(body())


def test_global_setpoints_carry_degE7_and_altitude_above_home():
    async def body():
        async with _vehicle(dialect.MAV_AUTOPILOT_PX4, refuse_interval=False) as (veh, got):
            veh.global_frame = True
            assert veh.goto((100.0, 200.0, 50.0))
            assert await settle(lambda: any(x.get_type() == "SET_POSITION_TARGET_GLOBAL_INT" for x in got))
            sp = next(x for x in got if x.get_type() == "SET_POSITION_TARGET_GLOBAL_INT")
            lat, lon, _ = RegionFrame(ORIGIN).to_geodetic((100.0, 200.0, 50.0))
            assert abs(sp.lat_int - lat * 1e7) <= 1 and abs(sp.lon_int - lon * 1e7) <= 1
            assert abs(sp.alt - 48.0) < 1e-3 and sp.coordinate_frame == 6  # home is 2 m above the ground

    run(body())
