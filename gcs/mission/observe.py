"""Detections in: TARGET_RELATIVE from each vehicle's camera -> target positions in the region frame.

The emulator (and any autopilot companion computer speaking upstream's TARGET_RELATIVE) reports
each target it sees with the target's id and position.  The frame decides the conversion:
``TARGET_OBS_FRAME_LOCAL_NED`` is the vehicle's local frame (through its learnt local origin),
``TARGET_OBS_FRAME_LOCAL_OFFSET_NED`` an offset from the vehicle's own position.  Body-frame and
other-frame observations need the attitude and the camera calibration; they are counted and left
out.

The buffer keeps, per step, the latest measurement of every target (the offline model fuses one
measurement per target per step) and only while its window is open -- from arrival at the nodes
to the end of the step -- so that positions measured in transit, at the wrong resolution, do not
count as the step's observation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gcs.fleet.frames import RegionFrame
from gcs.fleet.state import VehicleState

FRAME_LOCAL_NED, FRAME_BODY_FRD, FRAME_LOCAL_OFFSET_NED, FRAME_OTHER = 0, 1, 2, 3


@dataclass
class DetectionBuffer:
    frame: RegionFrame
    vehicles: Callable[[int], VehicleState | None]
    accepting: set[int] = field(default_factory=set)  # sysids whose detections count now
    latest: dict[int, tuple[float, float]] = field(default_factory=dict)
    by_vehicle: dict[int, int] = field(default_factory=dict)
    window_by_vehicle: dict[int, int] = field(default_factory=dict)  # this step's window only
    received: int = 0
    used: int = 0
    unusable_frame: int = 0
    outside_window: int = 0
    last_at: float | None = None  # monotonic time of the last detection taken in this window

    def open(self, sysids: set[int]) -> None:
        self.latest = {}
        self.last_at = None
        self.accepting = set(sysids)
        self.window_by_vehicle = {}

    def close(self) -> dict[int, tuple[float, float]]:
        self.accepting = set()
        out, self.latest = self.latest, {}
        return out

    def feed(self, sysid: int, msg: Any) -> None:
        self.received += 1
        if sysid not in self.accepting:
            self.outside_window += 1
            return
        v = self.vehicles(sysid)
        if v is None:
            return
        xy = self.to_region(v, msg)
        if xy is None or not (
            math.isfinite(xy[0]) and math.isfinite(xy[1])
        ):  # NaN/inf never reach the tracker
            self.unusable_frame += 1
            return
        self.latest[int(msg.id)] = xy
        self.last_at = time.monotonic()
        self.by_vehicle[sysid] = self.by_vehicle.get(sysid, 0) + 1
        self.window_by_vehicle[sysid] = self.window_by_vehicle.get(sysid, 0) + 1
        self.used += 1

    def to_region(self, v: VehicleState, msg: Any) -> tuple[float, float] | None:
        if msg.frame == FRAME_LOCAL_NED:
            o = self.frame.local_origin(v)
            if o is None:
                return None
            return o[0] + msg.y, o[1] + msg.x
        if msg.frame == FRAME_LOCAL_OFFSET_NED:
            p = self.frame.position(v)
            if p is None:
                return None
            return p[0] + msg.y, p[1] + msg.x
        return None
