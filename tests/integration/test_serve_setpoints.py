"""Setpoint streams over real UDP: the rate, renewal, and the expiry that stops a stale stream."""

from __future__ import annotations

import asyncio
import time

import pytest
from mav_peer import Peer, settle
from pymavlink.dialects.v20 import common as dialect
from waiting import quiet_for

from gcs.fleet.adapters.pymavlink_vehicle import PymavlinkVehicle
from gcs.fleet.frames import RegionFrame
from gcs.fleet.state import Fleet
from gcs.mission.setpoints import SetpointStreams
from vehicles.geodesy import Origin
from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import Requester

pytestmark = pytest.mark.integration

ORIGIN = Origin(47.397742, 8.545594, 488.0)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 90))


async def _one_vehicle():
    link = MavLink(dialect, sysid=255)
    await link.open("127.0.0.1", 0)
    fleet = Fleet(link_timeout_s=5)
    link.add_handler(fleet.feed)
    peer = await Peer(1).open()
    to = link.local_address
    peer.heartbeat(to)
    lat, lon = int(ORIGIN.lat * 1e7), int(ORIGIN.lon * 1e7)
    peer.send(
        dialect.MAVLink_home_position_message(
            lat, lon, int(ORIGIN.alt * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
        ),
        to,
    )
    assert await settle(lambda: 1 in fleet.vehicles and fleet.vehicles[1].home is not None)
    veh = PymavlinkVehicle(fleet.vehicles[1], RegionFrame(ORIGIN), link, Requester(link))
    return link, peer, veh


def _setpoint_times(peer: Peer) -> list[float]:
    return [t for t, m in peer.stamped if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]


async def _barrier(link: MavLink, peer: Peer) -> None:
    """Everything the link sent before this call has reached the peer (loopback UDP keeps the order)."""
    before = sum(m.get_type() == "HEARTBEAT" for m in peer.received)
    link.send(1, link.heartbeat_message())
    assert await settle(lambda: sum(m.get_type() == "HEARTBEAT" for m in peer.received) > before), "barrier"


EXPIRY_S = 2.0  # the stream's expiry: 10x the stalls of a busy machine between two renewals
QUIET_S = 1.0  # after the expiry, watch this long (20 stream periods) for a stale setpoint


def test_stream_runs_at_its_rate_while_renewed_and_stops_after_the_expiry():
    async def body():
        link, peer, veh = await _one_vehicle()
        peer.stamped = []
        peer.on_message = lambda m, addr: peer.stamped.append((time.monotonic(), m))
        expired: list[tuple[int, float]] = []
        streams = SetpointStreams(rate_hz=20.0, expiry_s=EXPIRY_S, wall=lambda s: s)
        streams.on_expired = lambda v: expired.append((v.sysid, time.monotonic()))
        streams.add(veh)
        task = asyncio.create_task(streams.run())
        try:
            started = time.monotonic()
            streams.set(1, (10.0, 20.0, 30.0))
            for _ in range(10):  # the mission is alive: it renews every 0.1 s for about 1 s
                await asyncio.sleep(0.1)  # the mission's own pace, not a synchronisation
                streams.renew()
            renewed_at = time.monotonic()
            assert await settle(lambda: expired, timeout=30), "the stream never expired"  # ... then it stalls
            ((sysid, expired_at),) = expired
            assert sysid == 1 and streams.streams[1].expired_count == 1
            assert expired_at - renewed_at >= EXPIRY_S, "expired before its expiry"
            await _barrier(link, peer)
            stopped = len(_setpoint_times(peer))
            await quiet_for(
                QUIET_S, "a stale setpoint after the expiry", lambda: len(_setpoint_times(peer)) > stopped
            )
            await _barrier(link, peer)
            assert len(_setpoint_times(peer)) == stopped, "a stale setpoint after the expiry"
            during = [t for t in _setpoint_times(peer) if t <= renewed_at]
            assert len(during) >= 4 * (renewed_at - started) * 0.9, "the stream ran slower than 4 Hz"
            sp = next(m for _, m in peer.stamped if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED")
            assert (round(sp.x, 2), round(sp.y, 2), round(sp.z, 2)) == (20.0, 10.0, -30.0)
            streams.set(1, (0.0, 0.0, 5.0))  # a new decision starts the stream again
            assert await settle(lambda: len(_setpoint_times(peer)) > stopped), (
                "the new decision was not streamed"
            )
        finally:
            task.cancel()
            peer.close(), link.close()

    run(body())


def test_rate_and_expiry_follow_the_vehicle_clock():
    """At --speedup 10 a 5 Hz stream is 50 Hz on the wall clock and a 20 s expiry is 2 s."""

    async def body():
        link, peer, veh = await _one_vehicle()
        peer.stamped = []
        peer.on_message = lambda m, addr: peer.stamped.append((time.monotonic(), m))
        expired: list[float] = []
        streams = SetpointStreams(rate_hz=5.0, expiry_s=10 * EXPIRY_S, wall=lambda s: s / 10.0)
        streams.on_expired = lambda v: expired.append(time.monotonic())
        streams.add(veh)
        task = asyncio.create_task(streams.run())
        try:
            start = time.monotonic()
            streams.set(1, (1.0, 1.0, 10.0))
            assert await settle(lambda: expired, timeout=30), "the stream never expired"
            elapsed = expired[0] - start
            # 2 s of wall time, not the 20 s the vehicle-second figure would be unscaled
            assert EXPIRY_S <= elapsed < 5 * EXPIRY_S, elapsed
            times = _setpoint_times(peer)
            # 50 Hz on the wall clock: at 5 Hz unscaled, 2 s would hold at most 11 setpoints
            assert len(times) >= 20, len(times)
        finally:
            task.cancel()
            peer.close(), link.close()

    run(body())
