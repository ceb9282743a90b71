"""Per-vehicle state over real UDP: loss, reconnection, reboot, uid conflicts, link quality, the vehicle clock."""

from __future__ import annotations

import asyncio
import logging
import time

import pytest
from mav_peer import Peer, closing_all, settle
from pymavlink.dialects.v20 import common as dialect

from gcs.fleet.state import Event, Fleet, LinkState, VehicleClock
from vehicles.mavlink.link import MavLink

pytestmark = pytest.mark.integration


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


LOSS_S = 2.0  # link timeout of the loss test: 10x the stalls a busy 2-core machine shows between two polls


async def _setup(timeout=LOSS_S):
    link = MavLink(dialect, sysid=255, link_timeout_s=timeout)
    await link.open("127.0.0.1", 0)
    events: list[tuple[Event, int]] = []
    fleet = Fleet(link_timeout_s=timeout, on_event=lambda e, v: events.append((e, v.sysid)))
    link.add_handler(fleet.feed)
    return link, fleet, events


def _attitude(boot_ms: int):
    return dialect.MAVLink_attitude_message(boot_ms, 0, 0, 0, 0, 0, 0)


def test_loss_after_timeout_then_found_again():
    async def body():
        link, fleet, events = await _setup(timeout=LOSS_S)
        p = await Peer(1).open()
        with closing_all(p, link):
            p.heartbeat(link.local_address)
            assert await settle(lambda: 1 in fleet.vehicles)
            assert fleet.watchdog() == []
            lost: list = []
            assert await settle(lambda: bool(lost.extend(fleet.watchdog()) or lost), timeout=30), "never lost"
            assert time.monotonic() - fleet.vehicles[1].last_heard >= LOSS_S, "lost before the link timeout"
            assert [v.sysid for v in lost] == [1] and fleet.vehicles[1].link is LinkState.LOST
            assert fleet.watchdog() == []  # reported once
            p.heartbeat(link.local_address)
            assert await settle(lambda: fleet.vehicles[1].link is LinkState.OK)
            assert events == [(Event.DISCOVERED, 1), (Event.LOST, 1), (Event.FOUND, 1)]

    run(body())


def _position(boot_ms: int):
    return dialect.MAVLink_global_position_int_message(boot_ms, 473977420, 85455940, 488000, 0, 0, 0, 0, 0)


def test_time_boot_going_back_with_boot_status_is_a_reboot():
    async def body():
        link, fleet, events = await _setup(timeout=5)
        p = await Peer(2).open()
        with closing_all(p, link):
            p.heartbeat(link.local_address)
            p.send(_position(60_000), link.local_address)
            assert await settle(lambda: 2 in fleet.vehicles and fleet.vehicles[2].time_boot_ms == 60_000)
            p.send(_position(59_500), link.local_address)  # reordering: not a reboot
            p.send(_position(1_000), link.local_address)  # one odd stamp, no silence: not a reboot either
            assert await settle(lambda: fleet.vehicles[2].messages == 4)
            assert fleet.vehicles[2].reboots == 0 and fleet.vehicles[2].time_boot_ms == 60_000
            # the evidence: the autopilot says it is booting (a silence would do too: tests/unit/test_foreign_state.py)
            p.send(dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 1, 3), link.local_address)  # MAV_STATE_BOOT
            p.send(_position(1_500), link.local_address)  # a fresh boot
            assert await settle(lambda: fleet.vehicles[2].reboots == 1)
            assert (Event.REBOOTED, 2) in events and fleet.vehicles[2].time_boot_ms == 1_500

    run(body())


def test_two_uids_under_one_sysid_are_warned_about(caplog):
    async def body():
        link, _, events = await _setup(timeout=5)
        p = await Peer(3).open()
        with closing_all(p, link):
            p.heartbeat(link.local_address)
            for uid in (0x1111, 0x2222):
                p.send(
                    dialect.MAVLink_autopilot_version_message(
                        0, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
                    ),
                    link.local_address,
                )
            assert await settle(lambda: (Event.UID_CONFLICT, 3) in events)

    with caplog.at_level(logging.ERROR, logger="gcs.state"):
        run(body())
    assert any("SYSID CONFLICT" in r.message for r in caplog.records)


def test_link_quality_counts_sequence_gaps():
    async def body():
        link, fleet, _ = await _setup(timeout=5)
        p = await Peer(4).open()
        with closing_all(p, link):
            for i in range(20):
                msg = dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
                data = p.pack(msg)
                if i % 4 == 3:
                    continue  # "lost on the radio": packed (sequence used) but never sent
                p.send_raw(data, link.local_address)
            assert await settle(lambda: 4 in fleet.vehicles and fleet.vehicles[4].messages == 15)
            v = fleet.vehicles[4]
            assert v.seq_lost == 4  # the last gap is not seen yet (no later packet)
            assert abs(v.link_quality - 15 / 19) < 1e-9

    run(body())


def test_telemetry_fills_the_state():
    async def body():
        link, fleet, _ = await _setup(timeout=5)
        p = await Peer(5).open()
        to = link.local_address
        with closing_all(p, link):
            p.send(dialect.MAVLink_heartbeat_message(2, 12, 128 | 1, (6 << 16), 4, 3), to)
            p.send(
                dialect.MAVLink_global_position_int_message(
                    1000, 473977420, 85455940, 538000, 50000, 0, 0, 0, 0
                ),
                to,
            )
            p.send(dialect.MAVLink_extended_sys_state_message(0, 2), to)
            p.send(dialect.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 12), to)
            p.send(dialect.MAVLink_battery_status_message(0, 0, 0, 0, [0] * 10, 0, 0, 0, 77), to)
            assert await settle(
                lambda: 5 in fleet.vehicles and fleet.vehicles[5].battery_remaining is not None
            )
            v = fleet.vehicles[5]
            assert v.armed and v.in_air and v.gps_fix == 3 and v.satellites == 12
            assert abs(v.lat - 47.397742) < 1e-9 and v.relative_alt == 50.0 and v.battery_remaining == 0.77
            assert v.flavour == "px4"

    run(body())


def test_gcs_heartbeats_from_other_ground_stations_are_not_vehicles():
    async def body():
        link, fleet, _ = await _setup(timeout=5)
        p = await Peer(200).open()
        with closing_all(p, link):
            p.send(dialect.MAVLink_heartbeat_message(dialect.MAV_TYPE_GCS, 8, 0, 0, 4, 3), link.local_address)
            assert await settle(lambda: link.stats.rx_messages == 1)
            assert fleet.vehicles == {}

    run(body())


def test_vehicle_clock_estimates_the_speedup():
    now = [0.0]
    clock = VehicleClock(clock=lambda: now[0])
    assert not clock.known and clock.scale == 1.0
    for i in range(31):  # 3 wall seconds of stamps at 10 Hz, 10 vehicle seconds per wall second
        now[0] = i * 0.1
        clock.observe(1, 1 + i * 1000)
    assert clock.known and abs(clock.scale - 10.0) < 1e-6
    assert abs(clock.wall(5.0) - 0.5) < 1e-6
    clock.restart(1)  # a confirmed reboot: the estimate for it restarts
    now[0] += 1.0
    assert clock.known is False
