"""The emulator carries an uploaded fence: a real ``sim_vehicles spawn`` process, the GCS's protocol code.

Uploaded and read back over loopback UDP, then enforced by the vehicle itself: a setpoint that the
configured rectangle would allow but the uploaded polygon does not is refused on board.
"""

from __future__ import annotations

import asyncio

import pytest
from emulator_harness import emulator_config
from waiting import until

from sim_vehicles.testing import spawn_fleet
from vehicles.geodesy import Origin, local_to_global
from vehicles.mavlink.dialect import load
from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import Requester
from vehicles.protocols.fence import differences, inclusion_fence
from vehicles.protocols.mission_protocol import MISSION_TYPE_FENCE, download, upload

pytestmark = pytest.mark.e2e

EMULATOR = {"telemetry_hz": 5.0, "fence_margin": 50.0, "offboard_loss_timeout": 30.0}
ORIGIN = Origin(47.397742, 8.545594, 488.0)  # the config's default origin
IGNORE_ALL_BUT_POSITION = 0b0000_1101_1111_1000


def to_geodetic(p):
    lat, lon, alt = local_to_global(ORIGIN, *p)
    return float(lat), float(lon), float(alt)


def test_fence_is_uploaded_read_back_and_enforced_by_the_vehicle(tmp_path):
    async def body():
        d = load()
        link = MavLink(d, sysid=255)
        port = (await link.open("127.0.0.1", 0))[1]
        req = Requester(link, timeout_s=1.0, retries=6)  # 20x the worst stall measured under load
        texts: list[str] = []
        link.add_handler(lambda m: texts.append(m.text) if m.get_type() == "STATUSTEXT" else None)
        cfg = emulator_config(tmp_path, EMULATOR)
        with spawn_fleet("--out", f"127.0.0.1:{port}", "--config", str(cfg), tmp=tmp_path, count=1):
            await until(lambda: 1 in link.peers, "the vehicle's first packet", 30.0)
            fence = inclusion_fence(to_geodetic, 400.0, 400.0, 0.0)
            await upload(req, 1, fence, MISSION_TYPE_FENCE)
            assert differences(fence, await download(req, 1, MISSION_TYPE_FENCE)) == []
            await until(
                lambda: any("polygon(s) uploaded" in t for t in texts), "the upload's STATUSTEXT", 30.0
            )

            def setpoint(north, east):
                return d.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, 1, IGNORE_ALL_BUT_POSITION, north, east, -20.0, 0, 0, 0, 0, 0, 0, 0, 0
                )

            link.send(1, setpoint(200.0, 100.0))  # inside both
            link.send(1, setpoint(200.0, -30.0))  # inside the 50 m rectangle, outside the uploaded fence
            # The configured rectangle (region + 50 m) allows (-30, 200): only the uploaded fence refuses it.
            await until(
                lambda: any("Geofence: setpoint" in t for t in texts),
                "the vehicle's refusal of a setpoint outside the uploaded fence",
                30.0,
            )
            refusals = [t for t in texts if "Geofence: setpoint" in t]
            assert len(refusals) == 1 and "(-30,200) outside fence" in refusals[0], refusals
        link.close()

    asyncio.run(asyncio.wait_for(body(), 120))
