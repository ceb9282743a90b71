"""The planner's frame <-> each vehicle's frames.

The planner works in the *region frame*: local ENU, origin at the region's south-west corner on
the ground (``[origin]``), x east, y north, z up.  A vehicle speaks two other frames:

* WGS-84 (GLOBAL_POSITION_INT, SET_POSITION_TARGET_GLOBAL_INT with relative altitude), which is
  unambiguous -- the geodesy is :mod:`vehicles.geodesy` (pymap3d), shared with the emulator;
* its own local NED frame (LOCAL_POSITION_NED, SET_POSITION_TARGET_LOCAL_NED), whose origin is
  wherever the autopilot put it (PX4: the EKF origin, usually where it booted).

So the position of a vehicle is always read from GLOBAL_POSITION_INT, and a local setpoint is
converted through the vehicle's local origin, learnt from HOME_POSITION (which carries both the
geodetic and the local position of home) or, failing that, from a GLOBAL/LOCAL position pair.
Over a few hundred metres the two tangent planes differ by far less than a centimetre.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gcs.fleet.state import VehicleState
from vehicles.geodesy import Origin, enu_to_geodetic, geodetic_to_enu

Point = tuple[float, float, float]


@dataclass(frozen=True)
class RegionFrame:
    """The region frame anchored at ``origin`` (ground altitude ``origin.alt`` AMSL)."""

    origin: Origin

    def to_enu(self, lat: float, lon: float, alt_amsl: float) -> Point:
        return _enu(self.origin, lat, lon, alt_amsl)

    def to_geodetic(self, p: Point) -> Point:
        lat, lon, alt = enu_to_geodetic(self.origin, *p)
        return float(lat), float(lon), float(alt)

    def position(self, v: VehicleState) -> Point | None:
        """Where the vehicle is, in the region frame (from GLOBAL_POSITION_INT)."""
        if v.lat is None or v.lon is None or v.alt_amsl is None:
            return None
        return self.to_enu(v.lat, v.lon, v.alt_amsl)

    def local_origin(self, v: VehicleState) -> Point | None:
        """The region-frame position of the vehicle's local NED origin, or None if not learnt yet."""
        if v.home is not None and v.home_local_ned is not None:
            he, hn, hu = self.to_enu(*v.home)
            x, y, z = v.home_local_ned
        elif v.local_ned is not None and v.lat is not None:
            he, hn, hu = self.position(v)  # type: ignore[misc]
            x, y, z = v.local_ned
        else:
            return None
        return he - y, hn - x, hu + z

    def to_local_ned(self, v: VehicleState, p: Point) -> Point | None:
        o = self.local_origin(v)
        if o is None:
            return None
        e, n, u = p[0] - o[0], p[1] - o[1], p[2] - o[2]
        return n, e, -u

    def relative_altitude(self, v: VehicleState, p: Point) -> float:
        """Altitude of ``p`` above the vehicle's home (GLOBAL_RELATIVE_ALT frames)."""
        home_alt = v.home[2] if v.home is not None else self.origin.alt
        return self.origin.alt + p[2] - home_alt


# The mission reads every vehicle's position on every tick (14 Hz at 200 vehicles) while its
# GLOBAL_POSITION_INT changes at the telemetry rate (5-10 Hz), and home never: pymap3d's 13 us per
# conversion was 5 % of a core at 200 vehicles.  The same (origin, lat, lon, alt) gives the same
# answer, so repeats are served from here (exact; 2048 entries hold several ticks of a 254-vehicle fleet).
@lru_cache(maxsize=2048)
def _enu(origin: Origin, lat: float, lon: float, alt_amsl: float) -> Point:
    e, n, u = geodetic_to_enu(origin, lat, lon, alt_amsl)
    return float(e), float(n), float(u)


def distances(points: np.ndarray) -> np.ndarray:
    """Pairwise 3-D distances of (A, 3) points, inf on the diagonal."""
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    np.fill_diagonal(d, np.inf)
    return d
