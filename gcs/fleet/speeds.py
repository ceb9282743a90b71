"""How fast each vehicle flies the GCS's position targets, read from its parameters (or set, with read-back).

Why: a move's deadline that assumes another vehicle's speed declares a vehicle flying at its own speed
"stalled".  ArduCopter flies GUIDED position targets at WPNAV_SPEED (5 m/s by default), climbs at
WPNAV_SPEED_UP (2.5) and descends at WPNAV_SPEED_DN (1.5), all in cm/s, accelerating at WPNAV_ACCEL;
PX4 at MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/_DN, MPC_ACC_HOR_MAX (m/s).  :meth:`Speeds.leg_s` is the time a
leg takes at those speeds; the mission's deadlines are a multiple of it (``[gcs.speeds]``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np

from gcs.onboard.failsafe_params import REAL32, Expected, read_param, set_param
from vehicles.protocols.commands import Requester

log = logging.getLogger("gcs.speeds")

# flavour -> field -> (parameter, its unit in m/s or m/s^2)
PARAMS: dict[str, dict[str, tuple[str, float]]] = {
    "ardupilot": {
        "horizontal": ("WPNAV_SPEED", 0.01),
        "up": ("WPNAV_SPEED_UP", 0.01),
        "down": ("WPNAV_SPEED_DN", 0.01),
        "accel": ("WPNAV_ACCEL", 0.01),
        "land": ("LAND_SPEED", 0.01),
    },
    "px4": {
        "horizontal": ("MPC_XY_VEL_MAX", 1.0),
        "up": ("MPC_Z_VEL_MAX_UP", 1.0),
        "down": ("MPC_Z_VEL_MAX_DN", 1.0),
        "accel": ("MPC_ACC_HOR_MAX", 1.0),
        "land": ("MPC_LAND_SPEED", 1.0),
    },
}


@dataclass(frozen=True)
class Speeds:
    """One vehicle's guided speeds (m/s) and horizontal acceleration (m/s^2), and where they came from."""

    horizontal: float = (
        5.0  # ArduCopter's defaults: the slowest stack we know, for a vehicle that says nothing
    )
    up: float = 2.5
    down: float = 1.5
    accel: float = 1.0
    land: float = 0.5  # the last metres of a LAND (ArduCopter LAND_SPEED, PX4 MPC_LAND_SPEED)
    source: str = "default"

    def leg_s(self, a: np.ndarray, b: np.ndarray) -> float:
        """Vehicle seconds from ``a`` to ``b`` (region frame, z up): the horizontal and vertical parts one
        after the other (ArduCopter slows its climb on a diagonal to keep the line), plus speeding up and
        slowing down."""
        d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
        horizontal = math.hypot(d[0], d[1])
        vertical = d[2] / self.up if d[2] > 0 else -d[2] / self.down
        ramp = self.horizontal / self.accel if horizontal > 0 else 0.0
        return horizontal / self.horizontal + vertical + ramp

    def as_record(self) -> dict[str, float | str]:
        return {
            "horizontal_mps": self.horizontal,
            "up_mps": self.up,
            "down_mps": self.down,
            "accel_mps2": self.accel,
            "land_mps": self.land,
            "source": self.source,
        }


def _usable(value: float | None) -> bool:
    return value is not None and math.isfinite(value) and value > 0


async def vehicle_speeds(
    req: Requester, sysid: int, flavour: str, wanted: dict[str, float | None], timeout_s: float = 1.0
) -> Speeds:
    """The vehicle's speeds: each ``wanted`` value that is not None is set first (and read back); the rest
    read.  A flavour without known parameters, or a parameter that does not answer, keeps the default."""
    table = PARAMS.get(flavour)
    out = Speeds()
    if table is None:
        return out
    found: dict[str, float] = {}
    for field, (name, unit) in table.items():
        want = wanted.get(field) if field in wanted else None
        if want is not None:
            got = await set_param(
                req,
                sysid,
                Expected(name, want / unit, REAL32, f"guided {field} speed"),
                flavour,
                timeout_s=timeout_s,
                retries=3,
            )
            if got is None or abs(got * unit - want) > 1e-3 * max(1.0, want):
                log.warning("sysid %d: %s = %g not taken (read back %s)", sysid, name, want / unit, got)
        else:
            r = await read_param(req, sysid, name, flavour, timeout_s=timeout_s, retries=3)
            got = None if r is None else r[0]
        if _usable(got):
            found[field] = float(got) * unit  # type: ignore[operator]
    if found:
        out = replace(out, **found, source="vehicle" if len(found) == len(table) else "vehicle (partly)")
    log.info(
        "sysid %d: guided speeds %.1f m/s across, %.1f up, %.1f down, accel %.1f (%s)",
        sysid,
        out.horizontal,
        out.up,
        out.down,
        out.accel,
        out.source,
    )
    return out
