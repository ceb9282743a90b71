"""The GCS link over real loopback UDP: address learning, routing, hijack refusal, bad input, tlog."""

from __future__ import annotations

import asyncio
import logging
import struct

import pytest
from mav_peer import Peer, closing_all, settle
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as dialect
from waiting import quiet_for, until

from gcs.fleet.state import Fleet
from gcs.records import TlogWriter
from vehicles.mavlink.link import MavLink

pytestmark = pytest.mark.integration


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20))


async def _link(**kw) -> MavLink:
    link = MavLink(dialect, sysid=250, compid=190, **kw)
    await link.open("127.0.0.1", 0)
    return link


def test_learns_addresses_and_routes_each_vehicle_to_its_own():
    async def body():
        link = await _link()
        a, b = await Peer(1).open(), await Peer(2).open()
        with closing_all(a, b, link):
            a.heartbeat(link.local_address)
            b.heartbeat(link.local_address)
            assert await settle(lambda: len(link.peers) == 2)
            assert link.peers[1].address == a.address and link.peers[2].address == b.address
            link.send(1, dialect.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            link.send(2, dialect.MAVLink_command_long_message(2, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0))
            assert await settle(lambda: a.received and b.received)
            for sysid in (1, 2):  # a barrier: whatever was misrouted before it would have arrived by now
                link.send(sysid, link.heartbeat_message())
            await until(
                lambda: "HEARTBEAT" in a.types() and "HEARTBEAT" in b.types(), "the barrier heartbeats"
            )
            assert [m.target_system for m in a.received if m.get_type() == "COMMAND_LONG"] == [1]
            assert [m.target_system for m in b.received if m.get_type() == "COMMAND_LONG"] == [2]
            assert a.received[0].get_srcSystem() == 250 and a.received[0].get_srcComponent() == 190
            assert not link.send(9, dialect.MAVLink_command_long_message(9, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0))
            assert link.stats.tx_no_address == 1

    run(body())


def test_second_address_with_same_sysid_is_refused_and_warned(caplog):
    async def body():
        link = await _link(link_timeout_s=5.0)
        fleet = Fleet()
        link.add_handler(fleet.feed)
        owner, intruder = await Peer(3).open(), await Peer(3).open()
        with closing_all(owner, intruder, link):
            owner.heartbeat(link.local_address)
            assert await settle(lambda: 3 in fleet.vehicles)
            before = fleet.vehicles[3].messages
            for _ in range(5):
                intruder.heartbeat(link.local_address)
            assert await settle(lambda: link.stats.dropped_hijack == 5)
            assert link.stats.hijack_warnings == 1  # loudly, but once per interval
            assert fleet.vehicles[3].messages == before  # the intruder's packets never reached the state
            assert link.peers[3].address == owner.address
            link.send(3, link.heartbeat_message())
            assert await settle(lambda: owner.received)
            await quiet_for(0.5, "a datagram to the intruder's address", lambda: intruder.received)

    with caplog.at_level(logging.WARNING, logger="gcs.link"):
        run(body())
    assert any("SYSID CONFLICT" in r.message for r in caplog.records)


def test_owner_silent_past_timeout_may_move_to_a_new_address():
    async def body():
        link = await _link(link_timeout_s=0.2)
        old, new = await Peer(4).open(), await Peer(4).open()
        with closing_all(old, new, link):
            old.heartbeat(link.local_address)
            assert await settle(lambda: 4 in link.peers)
            await until(
                lambda: link.clock() - link.peers[4].last_heard > link.link_timeout_s,
                "the old address to be silent for longer than the link timeout",
            )
            new.heartbeat(link.local_address)
            assert await settle(lambda: link.peers[4].address == new.address)
            assert link.stats.dropped_hijack == 0

    run(body())


def test_bad_input_is_dropped_and_counted_and_good_frames_still_decode():
    async def body():
        link = await _link()
        got: list = []
        link.add_handler(lambda m: got.append(m.get_type()))
        p = await Peer(5).open()
        with closing_all(p, link):
            to = link.local_address
            good = p.pack(dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
            bad_crc = bytearray(good)
            bad_crc[-1] ^= 0xFF
            p.send_raw(b"\x00garbage that is not mavlink\x01\x02", to)
            p.send_raw(bytes(bad_crc), to)
            p.send_raw(good[: len(good) // 2], to)  # truncated
            p.send_raw(good, to)
            p.send(dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3), to, mavlink1=True)
            assert await settle(lambda: len(got) == 2)
            await quiet_for(0.5, "a message decoded from the garbage", lambda: len(got) > 2)
            assert got == ["HEARTBEAT", "HEARTBEAT"]  # MAVLink 2 and MAVLink 1
            assert link.stats.dropped_bad >= 3
            assert link.stats.rx_messages == 2

    run(body())


def test_failing_handler_is_counted_and_the_next_handler_still_runs():
    async def body():
        link = await _link()
        seen = []

        def broken(m):
            raise RuntimeError("bug in a handler")

        link.add_handler(broken)
        link.add_handler(lambda m: seen.append(m))
        p = await Peer(6).open()
        with closing_all(p, link):
            p.heartbeat(link.local_address)
            assert await settle(lambda: seen)
            assert link.stats.handler_errors == 1

    run(body())


def test_gcs_heartbeat_reaches_every_vehicle_as_mav_type_gcs():
    async def body():
        link = await _link()
        peers = [await Peer(s).open() for s in (7, 8)]
        task = None
        try:
            for p in peers:
                p.heartbeat(link.local_address)
            assert await settle(lambda: len(link.peers) == 2)
            task = asyncio.create_task(link.heartbeat_loop(lambda: 0.05))
            assert await settle(lambda: all(len(p.received) >= 2 for p in peers))
            hb = peers[0].received[0]
            assert (
                hb.get_type() == "HEARTBEAT" and hb.type == dialect.MAV_TYPE_GCS and hb.get_srcSystem() == 250
            )
        finally:
            if task:
                task.cancel()
            for p in peers:
                p.close()
            link.close()

    run(body())


def test_tlog_holds_what_was_sent_and_received_and_pymavlink_reads_it(tmp_path):
    path = tmp_path / "x.tlog"

    async def body():
        tlog = TlogWriter(path)
        link = await _link(recorder=tlog)
        p = await Peer(9).open()
        with closing_all(p, link, tlog):
            p.heartbeat(link.local_address)
            assert await settle(lambda: 9 in link.peers)
            link.send(
                9,
                dialect.MAVLink_set_position_target_local_ned_message(
                    0, 9, 1, 1, 0xFF8, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0
                ),
            )
            assert await settle(lambda: p.received)

    run(body())
    raw = path.read_bytes()
    (stamp,) = struct.unpack(">Q", raw[:8])
    assert stamp > 1_600_000_000 * 1_000_000  # microseconds since the epoch
    conn = mavutil.mavlink_connection(str(path))
    types = []
    while (m := conn.recv_match()) is not None:
        types.append((m.get_type(), m.get_srcSystem()))
    assert ("HEARTBEAT", 9) in types
    assert ("SET_POSITION_TARGET_LOCAL_NED", 250) in types
