"""The take-off guard: a vehicle that climbs past where it was sent is stopped at once.

Why: NAV_TAKEOFF's param 7 is AMSL on PX4 and relative on ArduCopter (ardupilot PR #34259), and a
stack we did not write may read it either way.  A GCS that sent PX4's 498 m AMSL to a vehicle that
reads it as 498 m *above home* watched it climb for a minute, 60 m through the ceiling, before its
take-off timeout fired.  Choosing the flavour well makes that rarer; only watching the
climb makes it harmless.  So every take-off has :class:`ClimbLimits` (its altitude plus a margin,
and never above the ceiling), the mission asks :meth:`TakeoffGuard.check` on every poll while the
vehicles climb, and a vehicle found above its limit is told to stop climbing at once
(``Vehicle.stop_climb``: HOLD / BRAKE) and then brought down to its layer by the mission's own
setpoint stream.  The check is a pure function of the measured states; only the stop is I/O.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from gcs.fleet.state import VehicleState

log = logging.getLogger("gcs.takeoff_guard")


@dataclass(frozen=True)
class ClimbLimits:
    """Where one vehicle's take-off must end (m above home)."""

    target_m: float
    margin_m: float
    ceiling_m: float

    @property
    def limit_m(self) -> float:
        return min(self.target_m + self.margin_m, self.ceiling_m)


def overshoot(state: VehicleState, limits: ClimbLimits) -> str | None:
    """Why this vehicle's climb must be stopped now, or None while it is within its limits."""
    alt = state.relative_alt
    if alt is None or alt <= limits.limit_m:
        return None
    if alt > limits.ceiling_m:
        return f"at {alt:.1f} m above home, above the ceiling {limits.ceiling_m:.0f} m"
    return (
        f"at {alt:.1f} m above home, past its take-off altitude {limits.target_m:.1f} m + "
        f"margin {limits.margin_m:.1f} m (did it read the take-off altitude in another frame?)"
    )


@dataclass
class TakeoffGuard:
    """Watches the climbs of one take-off; remembers who was stopped and why."""

    limits: dict[int, ClimbLimits]  # sysid -> limits
    tripped: dict[int, str] = field(default_factory=dict)  # sysid -> why

    def check(self, states: dict[int, VehicleState]) -> list[int]:
        """The sysids that passed their limit since the last check (each reported once)."""
        new = []
        for sysid, lim in self.limits.items():
            if sysid in self.tripped or sysid not in states:
                continue
            why = overshoot(states[sysid], lim)
            if why is not None:
                self.tripped[sysid] = why
                log.error(
                    "sysid %d: take-off guard: %s; stopping the climb and bringing it to its layer",
                    sysid,
                    why,
                )
                new.append(sysid)
        return new
