"""The mission's fence as the vehicles carry it: one inclusion polygon and a ceiling.

Shared by the ground station (which builds, uploads and verifies it) and the emulator (which
stores and enforces it), so both sides agree on the encoding:

* the polygon is the region grown by ``margin`` on every side, its four corners as
  MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION items (param1 = number of vertices, param2 = the
  inclusion group 0), positions in degE7 in MAV_FRAME_GLOBAL, counter-clockwise from the south-west
  corner;
* the ceiling is not a mission item: it goes through the autopilot's parameters (PX4
  ``GF_MAX_VER_DIST``, ArduPilot ``FENCE_ALT_MAX``), see :mod:`gcs.onboard.failsafe_params`.

Pure functions only: no I/O here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from vehicles.geodesy import from_degE7, to_degE7
from vehicles.protocols.mission_protocol import MissionItem

MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT = 0, 5
# Frames that mean the same thing for a vertex (only lat/lon matter): a vehicle may answer with either.
_SAME_FRAME = {MAV_FRAME_GLOBAL: 0, MAV_FRAME_GLOBAL_INT: 0, 3: 0, 6: 0, 10: 0, 11: 0}

ToGeodetic = Callable[[tuple[float, float, float]], tuple[float, float, float]]


@dataclass(frozen=True)
class Polygon:
    """A closed polygon of (lat, lon) vertices in degrees (last vertex joins the first)."""

    vertices: tuple[tuple[float, float], ...]

    def contains(self, lat: float, lon: float) -> bool:
        """Even-odd rule; over a field of a few km the lat/lon plane is as good as a local one."""
        inside = False
        vs = self.vertices
        for i in range(len(vs)):
            (y0, x0), (y1, x1) = vs[i], vs[(i + 1) % len(vs)]
            if (y0 > lat) != (y1 > lat):
                x_cross = x0 + (lat - y0) * (x1 - x0) / (y1 - y0)
                if lon < x_cross:
                    inside = not inside
        return inside


def region_corners(length: float, width: float, margin: float) -> list[tuple[float, float]]:
    """The region frame's corners of the fence, counter-clockwise from the south-west one."""
    return [
        (-margin, -margin),
        (length + margin, -margin),
        (length + margin, width + margin),
        (-margin, width + margin),
    ]


def inclusion_fence(to_geodetic: ToGeodetic, length: float, width: float, margin: float) -> list[MissionItem]:
    """The FENCE mission of a ``length`` x ``width`` region grown by ``margin`` (region frame in, degE7 out)."""
    corners = region_corners(length, width, margin)
    items = []
    for seq, (x, y) in enumerate(corners):
        lat, lon, _alt = to_geodetic((x, y, 0.0))
        items.append(
            MissionItem(
                seq=seq,
                frame=MAV_FRAME_GLOBAL,
                command=MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                param1=float(len(corners)),
                x=int(to_degE7(lat)),
                y=int(to_degE7(lon)),
            )
        )
    return items


def polygons_of(items: Sequence[MissionItem]) -> tuple[list[Polygon], list[str]]:
    """The inclusion polygons a FENCE mission describes, and the reasons for any item not understood.

    Consecutive vertex items with the same param1 (vertex count) form one polygon, as in PX4 and
    ArduPilot; circles, exclusion zones and return points are reported, not enforced here.
    """
    polygons: list[Polygon] = []
    problems: list[str] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command != MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION:
            problems.append(f"item {it.seq}: command {it.command} not supported")
            i += 1
            continue
        n = int(it.param1)
        group = items[i : i + n]
        if n < 3 or len(group) < n or any(g.command != it.command or int(g.param1) != n for g in group):
            problems.append(f"item {it.seq}: polygon of {n} vertices is incomplete")
            i += max(1, len(group))
            continue
        polygons.append(Polygon(tuple((float(from_degE7(g.x)), float(from_degE7(g.y))) for g in group)))
        i += n
    return polygons, problems


def differences(sent: Sequence[MissionItem], got: Sequence[MissionItem]) -> list[str]:
    """Why a read-back fence is not the one uploaded (empty when it is): one line per difference.

    Vertices are compared to 1e-7 degree (the encoding's resolution, ~1 cm); a vehicle may answer
    with any global frame, since only latitude and longitude matter for a vertex.
    """
    out: list[str] = []
    if len(sent) != len(got):
        out.append(f"{len(got)} items read back, {len(sent)} uploaded")
    for a, b in zip(sent, got, strict=False):
        if a.command != b.command:
            out.append(f"item {a.seq}: command {b.command}, uploaded {a.command}")
        if _SAME_FRAME.get(a.frame, a.frame) != _SAME_FRAME.get(b.frame, b.frame):
            out.append(f"item {a.seq}: frame {b.frame}, uploaded {a.frame}")
        if round(a.param1) != round(b.param1):
            out.append(f"item {a.seq}: param1 {b.param1:g}, uploaded {a.param1:g}")
        if abs(a.x - b.x) > 1 or abs(a.y - b.y) > 1:
            out.append(f"item {a.seq}: vertex ({b.x}, {b.y}), uploaded ({a.x}, {a.y}) degE7")
    return out
