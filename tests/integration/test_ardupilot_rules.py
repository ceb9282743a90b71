"""What ArduCopter 4.0.7 and 3.5.7 taught the adapter, checked against scripted peers that answer as they do.

The SITL flights (test_sitl_e2e.py) prove the whole; these pin each rule on its own, fast: no NaN to an
ArduPilot (4.0 aborts on a NaN in param 5 or 6 of any COMMAND_LONG), SET_MODE where DO_SET_MODE is
unsupported (3.5, answered by a COMMAND_ACK for "command" 11), AUTOPILOT_VERSION by 520 where 512 is
unknown (3.5), and a take-off unanswered as COMMAND_INT tried again as COMMAND_LONG -- or not tried as
COMMAND_INT at all when AUTOPILOT_VERSION declares no COMMAND_INT.
"""

from __future__ import annotations

import asyncio
import contextlib
import math

import pytest
from mav_peer import Peer, closing_all, settle
from pymavlink.dialects.v20 import common as dialect

from gcs.fleet.adapters.pymavlink_vehicle import ARDUCOPTER, GENERIC, PymavlinkVehicle
from gcs.fleet.frames import RegionFrame
from gcs.fleet.state import Fleet
from vehicles.geodesy import Origin
from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import NO_NAN, Requester, UnsafeParameter, check_params

ORIGIN = Origin(47.397742, 8.545594, 488.0)
COMMAND_INT_CAPABILITY = 8


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20))


@contextlib.asynccontextmanager
async def vehicle(
    autopilot: int,
    unsupported: set[int] = frozenset(),
    ignore: set[str] = frozenset(),
    capabilities: int = 0xFBEF,
):
    """``(veh, got)`` over loopback: the peer answers every COMMAND_LONG ACCEPTED except ``unsupported`` ones,
    SET_MODE with ArduPilot's COMMAND_ACK(11), 520 and 512 with AUTOPILOT_VERSION, and ignores ``ignore``."""
    link = MavLink(dialect, sysid=255)
    await link.open("127.0.0.1", 0)
    fleet = Fleet(link_timeout_s=5)
    link.add_handler(fleet.feed)
    req = Requester(link, timeout_s=0.3, retries=1)
    peer = await Peer(1).open()
    got: list = []

    def on_message(m, addr):
        kind = m.get_type()
        got.append(m)
        if kind in ignore:
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            result = 3 if m.command in unsupported else 0
            peer.send(dialect.MAVLink_command_ack_message(m.command, result, 0, 0, 255, 190), addr)
            if result == 0 and (m.command == 520 or (m.command == 512 and int(m.param1) == 148)):
                peer.send(
                    dialect.MAVLink_autopilot_version_message(
                        capabilities, 0x030507FF, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 42, [0] * 18
                    ),
                    addr,
                )
        elif kind == "SET_MODE":
            peer.send(
                dialect.MAVLink_command_ack_message(11, 0 if m.base_mode & 1 else 4, 0, 0, 255, 190), addr
            )

    peer.on_message = on_message
    to = link.local_address
    peer.send(dialect.MAVLink_heartbeat_message(2, autopilot, 1, 0, 3, 3), to)
    lat, lon = int(ORIGIN.lat * 1e7), int(ORIGIN.lon * 1e7)
    peer.send(
        dialect.MAVLink_home_position_message(
            lat, lon, int(ORIGIN.alt * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
        ),
        to,
    )
    assert await settle(lambda: 1 in fleet.vehicles and fleet.vehicles[1].home is not None)
    with closing_all(peer, link):
        yield PymavlinkVehicle(fleet.vehicles[1], RegionFrame(ORIGIN), link, req), got


def of(got, kind, command=None):
    return [m for m in got if m.get_type() == kind and (command is None or m.command == command)]


def finite(m) -> bool:
    return all(math.isfinite(getattr(m, f"param{i}")) for i in range(1, 8))


@pytest.mark.unit
def test_a_nan_parameter_is_refused_before_sending_unless_the_flavour_documents_it():
    with pytest.raises(UnsafeParameter, match="param 5 = nan"):
        check_params(1, 22, (0, 0, 0, 0, math.nan, 0, 10), NO_NAN)
    with pytest.raises(UnsafeParameter, match="param 7 = inf"):
        check_params(1, 22, (0, 0, 0, 0, 0, 0, math.inf), GENERIC.nan_params)  # inf is never "unchanged"
    check_params(
        1, 22, (0, 0, 0, math.nan, math.nan, math.nan, 10), GENERIC.nan_params
    )  # PX4's documented NaNs
    assert ARDUCOPTER.nan_params == frozenset() and ARDUCOPTER.unset(22, 5) == 0.0


@pytest.mark.integration
def test_arducopter_gets_no_nan_in_its_take_off_land_or_return():
    async def body():
        async with vehicle(dialect.MAV_AUTOPILOT_ARDUPILOTMEGA) as (veh, got):
            await veh.takeoff(12.0)
            await veh.land()
            await veh.return_to_launch()
            sent = of(got, "COMMAND_LONG")
            assert {m.command for m in sent} >= {176, 22, 21, 20}
            assert all(finite(m) for m in sent), [m for m in sent if not finite(m)]
            assert of(got, "COMMAND_LONG", 22)[0].param7 == 12.0
            assert not veh.goto((1.0, math.nan, 3.0)) and veh.setpoints_refused == 1  # never a NaN setpoint

    run(body())


@pytest.mark.integration
def test_set_mode_message_where_do_set_mode_is_unsupported_and_from_then_on():
    async def body():
        async with vehicle(dialect.MAV_AUTOPILOT_ARDUPILOTMEGA, unsupported={176}) as (veh, got):
            await veh.set_mode("offboard")
            await veh.set_mode("land")
            modes = of(got, "SET_MODE")
            assert [(m.base_mode, m.custom_mode) for m in modes] == [(1, 4), (1, 9)]  # GUIDED, LAND
            assert len(of(got, "COMMAND_LONG", 176)) == 1  # asked once; the message from then on
            assert veh.mode_by_message

    run(body())


@pytest.mark.integration
def test_autopilot_version_by_520_where_request_message_is_unsupported():
    async def body():
        async with vehicle(dialect.MAV_AUTOPILOT_ARDUPILOTMEGA, unsupported={512}) as (veh, got):
            msg = await veh.req.autopilot_version(1)
            assert msg.flight_sw_version == 0x030507FF and veh.state.uid == 42
            assert of(got, "COMMAND_LONG", 520)[0].param1 == 1

    run(body())


@pytest.mark.integration
def test_a_take_off_unanswered_as_command_int_goes_again_as_command_long():
    async def body():
        async with vehicle(dialect.MAV_AUTOPILOT_GENERIC, ignore={"COMMAND_INT"}) as (veh, got):
            assert (
                veh.flavour is GENERIC and veh.state.uid is None
            )  # capabilities unknown: COMMAND_INT is tried
            await veh.takeoff(10.0)
            assert of(got, "COMMAND_INT", 22) and of(got, "COMMAND_LONG", 22)
            assert of(got, "COMMAND_LONG", 22)[0].param7 == 10.0  # above home (the generic reading)

    run(body())


@pytest.mark.integration
def test_declared_capabilities_are_honoured_no_command_int_when_it_declares_none():
    async def body():
        async with vehicle(dialect.MAV_AUTOPILOT_GENERIC, capabilities=8192) as (veh, got):  # MAVLink 2 only
            await veh.req.autopilot_version(1)
            assert veh.state.uid == 42 and not veh.state.capabilities & COMMAND_INT_CAPABILITY
            await veh.takeoff(10.0)
            assert not of(got, "COMMAND_INT") and of(got, "COMMAND_LONG", 22)

    run(body())
