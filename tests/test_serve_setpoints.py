"""Setpoint streams over real UDP: the rate, renewal, and the expiry that stops a stale stream."""

from __future__ import annotations

import asyncio
import time

import pytest
from mav_peer import Peer, settle
from pymavlink.dialects.v20 import common as dialect

from gcs.mission.setpoints import SetpointStreams
from vehicles.adapters.pymavlink_vehicle import PymavlinkVehicle
from vehicles.commands import Requester
from vehicles.frames import RegionFrame
from vehicles.geodesy import Origin
from vehicles.link import MavLink
from vehicles.state import Fleet

pytestmark = pytest.mark.integration

ORIGIN = Origin(47.397742, 8.545594, 488.0)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20))


async def _one_vehicle():
    link = MavLink(dialect, sysid=255)
    await link.open("127.0.0.1", 0)
    fleet = Fleet(link_timeout_s=5)
    link.add_handler(fleet.feed)
    peer = await Peer(1).open()
    to = link.local_address
    peer.heartbeat(to)
    lat, lon = int(ORIGIN.lat * 1e7), int(ORIGIN.lon * 1e7)
    peer.send(dialect.MAVLink_home_position_message(lat, lon, int(ORIGIN.alt * 1000), 0, 0, 0, [1, 0, 0, 0],
                                                    0, 0, 0), to)
    assert await settle(lambda: 1 in fleet.vehicles and fleet.vehicles[1].home is not None)
    veh = PymavlinkVehicle(fleet.vehicles[1], RegionFrame(ORIGIN), link, Requester(link))
    return link, peer, veh


def _setpoint_times(peer: Peer) -> list[float]:
    return [t for t, m in peer.stamped if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]


def test_stream_runs_at_its_rate_while_renewed_and_stops_after_the_expiry():
    async def body():
        link, peer, veh = await _one_vehicle()
        peer.stamped = []
        peer.on_message = lambda m, addr: peer.stamped.append((time.monotonic(), m))
        expired = []
        streams = SetpointStreams(rate_hz=20.0, expiry_s=0.3, wall=lambda s: s)
        streams.on_expired = lambda v: expired.append(v.sysid)
        streams.add(veh)
        task = asyncio.create_task(streams.run())
        try:
            streams.set(1, (10.0, 20.0, 30.0))
            for _ in range(10):  # the mission is alive: it renews every 0.1 s for 1 s
                await asyncio.sleep(0.1)
                streams.renew()
            renewed_until = time.monotonic()
            await asyncio.sleep(0.8)  # ... then it stalls
            times = _setpoint_times(peer)
            during = [t for t in times if t <= renewed_until]
            after = [t for t in times if t > renewed_until + 0.3 + 0.1]
            assert len(during) >= 15  # ~20 Hz for 1 s (>= 4 Hz by far)
            assert after == []  # nothing after the expiry: no stale setpoints forever
            assert expired == [1] and streams.streams[1].expired_count == 1
            sp = [m for _, m in peer.stamped if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"][0]
            assert (round(sp.x, 2), round(sp.y, 2), round(sp.z, 2)) == (20.0, 10.0, -30.0)
            streams.set(1, (0.0, 0.0, 5.0))  # a new decision starts the stream again
            await asyncio.sleep(0.1)
            assert len(_setpoint_times(peer)) > len(times)
        finally:
            task.cancel()
            peer.close(), link.close()

    run(body())


def test_rate_and_expiry_follow_the_vehicle_clock():
    """At --speedup 10 a 5 Hz stream is 50 Hz on the wall clock and a 1 s expiry is 0.1 s."""
    async def body():
        link, peer, veh = await _one_vehicle()
        peer.stamped = []
        peer.on_message = lambda m, addr: peer.stamped.append((time.monotonic(), m))
        streams = SetpointStreams(rate_hz=5.0, expiry_s=1.0, wall=lambda s: s / 10.0)
        streams.add(veh)
        task = asyncio.create_task(streams.run())
        try:
            start = time.monotonic()
            streams.set(1, (1.0, 1.0, 10.0))
            await asyncio.sleep(0.5)
            times = _setpoint_times(peer)
            assert all(t - start < 0.1 + 0.05 for t in times)  # expired after 0.1 s wall
            assert 3 <= len(times) <= 8  # ~0.02 s apart: 50 Hz wall
        finally:
            task.cancel()
            peer.close(), link.close()

    run(body())
