"""Foreign senders over real loopback UDP: a MAVSDK-like SYSTEM_TIME and a camera component change nothing.

Two peers speak under one sysid from one socket each (autopilot compid 1, camera compid 100), as a
vehicle with a companion camera does; the GCS's link and Fleet decode them as in ``gcs serve``.
"""

from __future__ import annotations

import asyncio

import pytest
from mav_peer import Peer, settle
from pymavlink.dialects.v20 import common as dialect

from gcs.fleet.state import Event, Fleet
from vehicles.mavlink.link import MavLink

pytestmark = pytest.mark.integration


def test_zero_system_time_and_a_camera_heartbeat_change_nothing_over_udp():
    async def body():
        link = MavLink(dialect, sysid=255, link_timeout_s=5)
        await link.open("127.0.0.1", 0)
        events: list[tuple[Event, int]] = []
        fleet = Fleet(link_timeout_s=5, on_event=lambda e, v: events.append((e, v.sysid)))
        link.add_handler(fleet.feed)
        ap, cam = await Peer(1, 1).open(), await Peer(1, 100).open()
        cam.transport.close()
        cam.transport = ap.transport  # one vehicle, one address: both components share the radio link
        to = link.local_address
        try:
            ap.send(dialect.MAVLink_heartbeat_message(2, 12, 1, 4 << 16 | 3 << 24, 3, 3), to)
            for i in range(20):
                ap.send(
                    dialect.MAVLink_global_position_int_message(
                        60_000 + 100 * i, 473977420, 85455940, 488000, 0, 0, 0, 0, 0
                    ),
                    to,
                )
                ap.send(dialect.MAVLink_system_time_message(1_700_000_000_000_000, 0), to)  # MAVSDK's zero
                cam.send(
                    dialect.MAVLink_heartbeat_message(30, 8, 128, 6 << 16, 4, 3), to
                )  # "armed", OFFBOARD
            assert await settle(lambda: 1 in fleet.vehicles and fleet.vehicles[1].messages >= 41, timeout=5.0)
            v = fleet.vehicles[1]
            assert not v.armed and v.custom_mode == 4 << 16 | 3 << 24 and v.system_status == 3
            assert v.time_boot_ms == 60_000 + 1900 and v.reboots == 0 and events == [(Event.DISCOVERED, 1)]
            assert set(v.components) == {1, 100} and v.components[100].type == 30 and v.seq_lost == 0
            assert link.stats.dropped_hijack == 0
        finally:
            ap.close(), link.close()

    asyncio.run(asyncio.wait_for(body(), 20))
