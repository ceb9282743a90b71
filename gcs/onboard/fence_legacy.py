"""The fence by ArduPilot's legacy protocol: FENCE_POINT / FENCE_FETCH_POINT and the FENCE_TOTAL parameter.

ArduCopter before 4.0 has no fence missions -- worse, it reads a fence MISSION_COUNT as a *mission*
upload and truncates the vehicle's mission (measured on 3.5.7), so a vehicle whose AUTOPILOT_VERSION
lacks MAV_PROTOCOL_CAPABILITY_MISSION_FENCE is never sent one.  4.0 takes both, and each reads back what
the other wrote.  The layout (AC_PolyFence_loader): point 0 is the return point (inside the polygon),
points 1..N the vertices, point N + 1 a copy of vertex 1; FENCE_TOTAL = N + 2.  FENCE_POINT has no
answer, so every point is confirmed by fetching it back; lat/lon travel as float32 (~0.5 m), so what
is compared is what a float32 holds of the uploaded vertex.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Sequence

from gcs.onboard.failsafe_params import INT8, Expected, read_param, set_param
from vehicles.geodesy import from_degE7, to_degE7
from vehicles.protocols.commands import Requester
from vehicles.protocols.exchange import ask
from vehicles.protocols.fence import MAV_FRAME_GLOBAL
from vehicles.protocols.mission_protocol import MISSION_TYPE_FENCE as FENCE
from vehicles.protocols.mission_protocol import MissionError, MissionItem

log = logging.getLogger("gcs.fence")

MAX_POINTS = 70  # what ArduCopter 3.5's storage holds (points past it read back as garbage)
RETRIES = 8


def as_float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def points_of(items: Sequence[MissionItem], inside: tuple[float, float]) -> list[tuple[float, float]]:
    """The legacy points of an inclusion polygon: return point ``inside``, the vertices, the first again."""
    vertices = [(float(from_degE7(i.x)), float(from_degE7(i.y))) for i in items]
    return [inside, *vertices, vertices[0]]


def items_of(points: Sequence[tuple[float, float]]) -> list[MissionItem]:
    """The vertices of legacy points as the mission protocol's items (float32 precision), to compare."""
    vertices = points[1:-1]
    return [
        MissionItem(
            seq=k,
            frame=MAV_FRAME_GLOBAL,
            command=5001,
            param1=float(len(vertices)),
            x=int(to_degE7(as_float32(lat))),
            y=int(to_degE7(as_float32(lon))),
        )
        for k, (lat, lon) in enumerate(vertices)
    ]


async def _fetch(req: Requester, sysid: int, idx: int, timeout_s: float) -> tuple[float, float] | None:
    d = req.link.dialect
    got = await ask(
        req,
        sysid,
        d.MAVLink_fence_fetch_point_message(sysid, 1, idx),
        "FENCE_POINT",
        lambda m: int(m.idx) == idx,
        timeout_s,
        RETRIES,
    )
    return None if got is None else (float(got.lat), float(got.lng))


async def upload(
    req: Requester,
    sysid: int,
    items: Sequence[MissionItem],
    inside: tuple[float, float],
    timeout_s: float = 1.0,
) -> None:
    """FENCE_TOTAL, then every point, each fetched back until it reads as sent; MissionError otherwise."""
    points = points_of(items, inside)
    if len(points) > MAX_POINTS:
        raise MissionError(
            sysid, FENCE, None, f"{len(points)} points: more than the {MAX_POINTS} a legacy fence holds"
        )
    total = Expected("FENCE_TOTAL", float(len(points)), INT8, "legacy fence points")
    if await set_param(req, sysid, total, "ardupilot", timeout_s=timeout_s) != len(points):
        raise MissionError(sysid, FENCE, None, f"FENCE_TOTAL = {len(points)} not taken (legacy fence)")
    d = req.link.dialect
    for idx, (lat, lon) in enumerate(points):
        want = (as_float32(lat), as_float32(lon))
        for _ in range(RETRIES):
            req.link.send(sysid, d.MAVLink_fence_point_message(sysid, 1, idx, len(points), lat, lon))
            if await _fetch(req, sysid, idx, timeout_s) == want:
                break
        else:
            raise MissionError(sysid, FENCE, None, f"legacy fence point {idx} never read back as sent")


async def download(req: Requester, sysid: int, timeout_s: float = 1.0) -> list[MissionItem]:
    """The polygon on board (FENCE_TOTAL, then FENCE_FETCH_POINT 0..TOTAL-1), as mission-protocol items."""
    got = await read_param(req, sysid, "FENCE_TOTAL", "ardupilot", timeout_s=timeout_s)
    if got is None:
        raise MissionError(sysid, FENCE, None, "no FENCE_TOTAL parameter: no legacy fence")
    total = int(round(got[0]))
    if total < 5:
        return []
    points = []
    for idx in range(total):
        p = await _fetch(req, sysid, idx, timeout_s)
        if p is None:
            raise MissionError(sysid, FENCE, None, f"legacy fence point {idx} of {total} never came")
        points.append(p)
    return items_of(points)
