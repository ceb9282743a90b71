"""The ground every emulator test flies over, and the one way they start a fleet on it.

Why shared: the emulator tests differ only in the ``[emulator]`` settings they are about (a failsafe
timeout, a telemetry rate, a fence margin); the region (a 400 m square over a depth-3 tree) and how
the fleet process is started and awaited are the same for all, so they are written once here.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping
from pathlib import Path

from sim_vehicles.testing import MavClient, spawn_fleet, write_config

# A quick airframe: fast climbs and turns so that a flight of a few simulated seconds gets somewhere.
AGILE = {
    "telemetry_hz": 5.0,
    "max_speed_xy": 15.0,
    "max_speed_up": 10.0,
    "max_speed_down": 10.0,
    "max_accel_xy": 8.0,
    "max_accel_z": 8.0,
}


def emulator_config(
    tmp: Path, emulator: Mapping[str, float], targets: Mapping[str, float] | None = None
) -> Path:
    """A fleet config in ``tmp``: the 400 m test region, a depth-3 tree, these targets and emulator settings."""

    def table(name: str, values: Mapping[str, float]) -> str:
        return f"[{name}]\n" + "".join(f"{k} = {v!r}\n" for k, v in values.items())

    text = table("region", {"length": 400.0, "width": 400.0}) + table("tree", {"depth": 3})
    if targets:
        text += table("targets", targets)
    return write_config(tmp, text + table("emulator", emulator))


@contextlib.contextmanager
def flying(
    tmp: Path, client: MavClient, cfg: Path, speedup: float, count: int, *args: str, first_sysid: int = 1
) -> Iterator[object]:
    """A ``sim_vehicles spawn`` of ``count`` vehicles on ``cfg`` sending to ``client``, once all are heard."""
    if first_sysid != 1:
        args = (*args, "--sysid-start", str(first_sysid))
    with spawn_fleet(
        "--out", client.out, "--config", str(cfg), "--speedup", str(speedup), *args, tmp=tmp, count=count
    ) as proc:
        client.wait_heartbeats(set(range(first_sysid, first_sysid + count)))
        yield proc
