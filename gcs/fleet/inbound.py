"""Validation at the link boundary: every field the GCS reads from the network, before anyone reads it.

Why here and not in each consumer: a NaN in TARGET_RELATIVE.x once reached the tracker and
``np.take`` raised, cancelling the mission's TaskGroup; a NaN in HOME_POSITION became
NaN setpoints.  One table says, per message type, which fields the GCS uses and the range each
must be in (finite, physically plausible, or a valid enum).  A frame that breaks a rule is dropped
whole -- never half-applied -- and counted by (message type, field), so ``summary.json`` shows
what a vehicle sent that we could not use.  Fields we do not read are not checked: an autopilot
may legitimately send NaN where MAVLink says "unknown" (HOME_POSITION.approach_*, for one).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger("gcs.inbound")

Range = tuple[float, float]

DEG7 = (-180e7, 180e7)
LAT7 = (-90e7, 90e7)
ALT_MM = (-1e6, 1e8)  # -1 km .. 100 km, in mm
LOCAL_M = (-1e7, 1e7)
SPEED_MS = (-1e3, 1e3)
SPEED_CMS = (-32768, 32767)

# message type -> {field: (lo, hi)}; every listed field must be a finite number in [lo, hi]
RULES: dict[str, dict[str, Range]] = {
    "HEARTBEAT": {
        "type": (0, 255),
        "autopilot": (0, 255),
        "base_mode": (0, 255),
        "custom_mode": (0, 2**32 - 1),
        "system_status": (0, 8),
    },
    "GLOBAL_POSITION_INT": {
        "lat": LAT7,
        "lon": DEG7,
        "alt": ALT_MM,
        "relative_alt": ALT_MM,
        "vx": SPEED_CMS,
        "vy": SPEED_CMS,
        "vz": SPEED_CMS,
    },
    "LOCAL_POSITION_NED": {
        "x": LOCAL_M,
        "y": LOCAL_M,
        "z": LOCAL_M,
        "vx": SPEED_MS,
        "vy": SPEED_MS,
        "vz": SPEED_MS,
    },
    "EXTENDED_SYS_STATE": {"landed_state": (0, 4)},
    "SYS_STATUS": {"battery_remaining": (-1, 100)},
    "BATTERY_STATUS": {"battery_remaining": (-1, 100)},
    "GPS_RAW_INT": {"fix_type": (0, 8)},
    "HOME_POSITION": {
        "latitude": LAT7,
        "longitude": DEG7,
        "altitude": ALT_MM,
        "x": LOCAL_M,
        "y": LOCAL_M,
        "z": LOCAL_M,
    },
    "TARGET_RELATIVE": {"id": (0, 255), "frame": (0, 3), "x": LOCAL_M, "y": LOCAL_M, "z": LOCAL_M},
    "POSITION_TARGET_LOCAL_NED": {"x": LOCAL_M, "y": LOCAL_M, "z": LOCAL_M},
    "POSITION_TARGET_GLOBAL_INT": {"lat_int": LAT7, "lon_int": DEG7, "alt": (-1e3, 1e5)},
}


def problem(msg: Any) -> str | None:
    """Why ``msg`` must be dropped (``"FIELD = VALUE: reason"``), or None if every field we read is fine."""
    rules = RULES.get(msg.get_type())
    if not rules:
        return None
    for name, (lo, hi) in rules.items():
        value = getattr(msg, name, None)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{name} = {value!r}: not a number"
        if not math.isfinite(value):
            return f"{name} = {value}: not finite"
        if not lo <= value <= hi:
            return f"{name} = {value}: outside [{lo:g}, {hi:g}]"
    return None


@dataclass
class InboundCheck:
    """Drops and counts frames whose fields are unusable; :meth:`accept` is called at the dispatch."""

    dropped: Counter = field(default_factory=Counter)  # "TYPE.field" -> frames dropped
    _warned: set[str] = field(default_factory=set)

    def accept(self, msg: Any) -> bool:
        why = problem(msg)
        if why is None:
            return True
        key = f"{msg.get_type()}.{why.split(' ', 1)[0]}"
        self.dropped[key] += 1
        if key not in self._warned:  # once per kind: a vehicle that keeps sending NaN must not flood the log
            self._warned.add(key)
            log.warning("sysid %d: %s dropped (%s)", msg.get_srcSystem(), msg.get_type(), why)
        return False

    @property
    def total(self) -> int:
        return sum(self.dropped.values())
