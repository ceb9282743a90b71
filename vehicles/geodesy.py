"""Local ENU / NED around a geographic origin <-> WGS-84, through pymap3d.

The planner thinks in a local ENU frame whose origin is the region's south-west corner
(x east, y north, z up); MAVLink speaks WGS-84 (GLOBAL_POSITION_INT, SET_POSITION_TARGET_GLOBAL_INT)
and local NED (LOCAL_POSITION_NED, TARGET_RELATIVE in TARGET_OBS_FRAME_LOCAL_NED).  Both ends of the
link use this module, so they agree to the millimetre; the conversions themselves are pymap3d's
(ellipsoidal, WGS-84), not hand-written flat-earth formulae.

Two conventions are offered.  ``enu_to_geodetic`` and friends are exact ellipsoidal ENU.
``local_to_global`` / ``global_to_local`` are what an autopilot's local frame means (PX4 does
the same): the horizontal position maps through the tangent plane, but altitude stays
``origin.alt + up`` -- a vehicle at constant local z flies at constant altitude above MSL, and
GLOBAL_POSITION_INT.relative_alt equals local z exactly, instead of drifting by the Earth's
curvature (0.3 m at 2 km).  The emulator and the GCS use this pair at the link.

Functions accept floats or numpy arrays (broadcast), and return the same shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

ArrayLike = float | np.ndarray


@dataclass(frozen=True)
class Origin:
    """WGS-84 latitude and longitude (degrees) and altitude above MSL (m) of local (0, 0, 0)."""

    lat: float
    lon: float
    alt: float

    def __post_init__(self) -> None:
        if not (-90.0 < self.lat < 90.0) or not (-180.0 <= self.lon <= 180.0):
            raise ValueError(f"origin ({self.lat}, {self.lon}) is not a valid latitude/longitude")


def enu_to_geodetic(origin: Origin, x: ArrayLike, y: ArrayLike, z: ArrayLike) -> tuple[ArrayLike, ...]:
    """Local ENU (east, north, up; m) -> (lat, lon, alt above MSL)."""
    return pymap3d.enu2geodetic(x, y, z, origin.lat, origin.lon, origin.alt)


def geodetic_to_enu(origin: Origin, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike) -> tuple[ArrayLike, ...]:
    """(lat, lon, alt above MSL) -> local ENU (east, north, up; m)."""
    return pymap3d.geodetic2enu(lat, lon, alt, origin.lat, origin.lon, origin.alt)


def ned_to_geodetic(origin: Origin, n: ArrayLike, e: ArrayLike, d: ArrayLike) -> tuple[ArrayLike, ...]:
    """Local NED (north, east, down; m) -> (lat, lon, alt above MSL)."""
    return pymap3d.ned2geodetic(n, e, d, origin.lat, origin.lon, origin.alt)


def geodetic_to_ned(origin: Origin, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike) -> tuple[ArrayLike, ...]:
    """(lat, lon, alt above MSL) -> local NED (north, east, down; m)."""
    return pymap3d.geodetic2ned(lat, lon, alt, origin.lat, origin.lon, origin.alt)


def local_to_global(origin: Origin, x: ArrayLike, y: ArrayLike, z: ArrayLike) -> tuple[ArrayLike, ...]:
    """Local (east, north, up) -> (lat, lon, alt above MSL) with alt = origin.alt + up."""
    lat, lon, _ = pymap3d.enu2geodetic(x, y, 0.0, origin.lat, origin.lon, origin.alt)
    return lat, lon, origin.alt + z


def global_to_local(origin: Origin, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike) -> tuple[ArrayLike, ...]:
    """(lat, lon, alt above MSL) -> local (east, north, up) with up = alt - origin.alt.

    Exact inverse of :func:`local_to_global`: the tangent-plane point under (lat, lon) lies above
    the ellipsoid by the curvature drop, so the first guess (on the ellipsoid) is refined once
    with that point's height (leaves < 1 um at 10 km instead of ~2 mm).
    """
    o = origin
    x, y, _ = pymap3d.geodetic2enu(lat, lon, o.alt, o.lat, o.lon, o.alt)
    _, _, h = pymap3d.enu2geodetic(x, y, 0.0, o.lat, o.lon, o.alt)
    x, y, _ = pymap3d.geodetic2enu(lat, lon, h, o.lat, o.lon, o.alt)
    return x, y, alt - o.alt


def enu_to_ned(x: ArrayLike, y: ArrayLike, z: ArrayLike) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
    """Same point, other axis convention: (east, north, up) -> (north, east, down)."""
    return y, x, -z


def ned_to_enu(n: ArrayLike, e: ArrayLike, d: ArrayLike) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
    """(north, east, down) -> (east, north, up)."""
    return e, n, -d


def to_degE7(deg: ArrayLike) -> int | np.ndarray:
    """Degrees -> MAVLink's int32 degE7, rounded to nearest (1e-7 deg ~ 1 cm)."""
    if isinstance(deg, float | int):  # the telemetry hot path: skip numpy for scalars
        return int(round(deg * 1e7))
    out = np.rint(np.asarray(deg, dtype=float) * 1e7).astype(np.int64)
    return int(out) if out.ndim == 0 else out


def from_degE7(value: ArrayLike) -> float | np.ndarray:
    """MAVLink's degE7 -> degrees."""
    out = np.asarray(value, dtype=float) / 1e7
    return float(out) if out.ndim == 0 else out
