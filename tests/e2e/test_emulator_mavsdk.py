"""MAVSDK 4.x (native binding) against the fleet: discovery, telemetry, arm, takeoff, offboard."""

from __future__ import annotations

import asyncio
import math
import socket

import pytest
from waiting import until

from sim_vehicles.testing import spawn_fleet, write_config

pytestmark = pytest.mark.e2e

CONFIG = """
[emulator]
max_speed_up = 6.0
max_speed_xy = 10.0
offboard_loss_timeout = 20.0  # COM_OF_LOSS_T: not under test here; 5 s of wall time at x4 for MAVSDK's 20 Hz
"""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def fly(port: int, count: int) -> dict:
    from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    out: dict = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        first = await sdk.first_autopilot(timeout_s=60.0)
        assert first is not None, "MAVSDK found no autopilot within 60 s"

        # a system appears with its first packet; it is known as a PX4 autopilot once its HEARTBEAT came
        async def every_vehicle_a_px4() -> dict | None:
            systems = await sdk.get_systems()
            by_id = {await s.get_system_id(): s for s in systems}
            kinds = [Autopilot(await s.autopilot_type()) for s in systems]
            return by_id if len(by_id) >= count and all(k == Autopilot.PX4 for k in kinds) else None

        by_id = await until(
            every_vehicle_a_px4, f"MAVSDK to know {count} vehicles as PX4 autopilots", 60, poll=0.1
        )
        out["sysids"] = sorted(by_id)
        out["autopilot"] = {i: Autopilot(await s.autopilot_type()).name for i, s in by_id.items()}
        out["has_autopilot"] = [await s.has_autopilot() for s in by_id.values()]
        out["positions"] = {}
        for i, s in by_id.items():
            async for pos in TelemetryAsync(s).subscribe_position():
                out["positions"][i] = pos
                break
        # fly the second vehicle (not the first discovered): commands must reach only it
        vehicle = by_id[max(by_id)]
        telemetry, action, offboard = TelemetryAsync(vehicle), ActionAsync(vehicle), OffboardAsync(vehicle)
        await action.set_takeoff_altitude(8.0)
        await action.arm()
        await action.takeoff()
        async for pos in telemetry.subscribe_position():
            if pos.relative_altitude_m > 7.5:
                break
        async for pv in telemetry.subscribe_position_velocity_ned():
            start = pv.position
            break
        goal = (start.north_m + 15.0, start.east_m - 10.0, -12.0)
        await offboard.set_position_ned(PositionNedYaw(*goal, 0.0))
        await offboard.start()
        out["offboard_active"] = await offboard.is_active()
        async for pv in telemetry.subscribe_position_velocity_ned():
            p = pv.position
            if math.dist((p.north_m, p.east_m, p.down_m), goal) < 1.0:
                out["arrived"] = (p.north_m, p.east_m, p.down_m)
                break
        mode = await telemetry.flight_mode()
        out["flight_mode"] = getattr(mode, "name", str(mode))
        await offboard.stop()
        other = by_id[min(by_id)]
        out["other_armed"] = await TelemetryAsync(other).armed()
    return out


def test_mavsdk_discovers_and_flies_offboard(tmp_path):
    port = free_udp_port()
    cfg = write_config(tmp_path, CONFIG)
    with spawn_fleet(
        "--out", f"127.0.0.1:{port}", "--config", str(cfg), "--speedup", "4", tmp=tmp_path, count=2
    ):
        result = asyncio.run(asyncio.wait_for(fly(port, 2), timeout=180))
    assert result["sysids"] == [1, 2]
    assert set(result["autopilot"].values()) == {"PX4"} and all(result["has_autopilot"])
    for pos in result["positions"].values():
        assert pos.latitude_deg == pytest.approx(47.397742, abs=0.05)
        assert pos.absolute_altitude_m == pytest.approx(488.0, abs=0.5)
    assert result["offboard_active"] and "arrived" in result
    assert result["flight_mode"] == "OFFBOARD"
    assert result["other_armed"] is False
