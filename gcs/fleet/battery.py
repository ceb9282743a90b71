"""What each vehicle's battery holds, as far as the GCS can believe it -- its report, or its own estimate.

The planned returns (gcs/mission/relief.py) stake a vehicle on this number, so a report is not taken
blindly.  It is *not believed* when the vehicle reports no battery (SYS_STATUS/BATTERY_STATUS -1, or
nothing at all), a value that is not a number or outside [0, 1], a value that jumps up in flight (a
pack does not recharge in the air), or a percentage its voltage contradicts (the voltage per cell,
read on a LiPo curve, says far *less* for long enough: a wrong BATT_CAPACITY, a stuck gauge).  A
percentage far below what the voltage says is believed: it is the cautious reading, and a voltage
that does not fall with the charge is what ArduCopter 4.0's own SITL reports (its simulated pack is
SIM_BATT_VOLTAGE less a load sag, whatever the mAh used).  Then, under ``[gcs] battery_unknown =
"estimate"``, the GCS estimates from the last believed value and the drain it learnt (or, lacking one,
the configured hover endurance) times the time since -- and says so once in the log and the journal;
under ``"refuse"`` the vehicle does not fly, or is brought home at once.  Pure: telemetry and times in.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger("gcs.battery")

# Resting voltage per LiPo cell against state of charge (a typical discharge curve).
CELL_SOC = np.array([0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00])
CELL_VOLTS = np.array([3.30, 3.50, 3.60, 3.68, 3.72, 3.75, 3.79, 3.83, 3.88, 3.95, 4.05, 4.20])
JUMP_UP = 0.05  # a rise larger than this in flight is not a battery
CONTRADICTION = 0.30  # |soc from voltage - reported| beyond this ...
CONTRADICTION_S = 10.0  # ... for this long (vehicle s): the report is not believed
RATE_WINDOW_S = 60.0  # vehicle seconds of believed reports the drain is learnt from
MIN_RATE_SPAN_S = 15.0  # at least this much of them (percentages come in whole points)


def soc_of_voltage(volts_per_cell: float) -> float:
    return float(np.interp(volts_per_cell, CELL_VOLTS, CELL_SOC))


@dataclass(frozen=True)
class BatteryView:
    """The GCS's view of one battery now."""

    remaining: float | None  # 0..1; None: nothing believable and no estimate allowed
    source: str  # "reported", "estimate" or "unknown"
    drain_per_s: float  # fraction per vehicle second (learnt, or 1 / endurance)
    why: str | None = None  # why the report is not believed (None: it is)


@dataclass
class BatteryTrack:
    """One vehicle's battery history (see the module docstring)."""

    endurance_s: float
    allow_estimate: bool = True
    cells: int | None = None
    believed: float | None = None  # the last believed remaining fraction ...
    believed_at: float = 0.0  # ... and when (vehicle s)
    distrust: str | None = None  # why reports are not believed now
    contradicted_since: float | None = None
    last_report: float | None = None
    history: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=2000))
    said: str | None = None  # the last reason logged
    learnt: float | None = None  # the last drain learnt from reports (kept across a swap, and a resume)

    def drain(self) -> float:
        """Fraction per vehicle second: the slope of believed reports; until there are enough of them, the
        drain learnt before (this airframe's last pack, or the GCS's run before a resume), else 1 / endurance
        -- a resumed GCS that forgot it would take a low pack for a full one's rate at the worst moment."""
        h = (
            [(t, r) for t, r in self.history if t >= (self.history[-1][0] - RATE_WINDOW_S)]
            if self.history
            else []
        )
        if len(h) >= 2 and h[-1][0] - h[0][0] >= MIN_RATE_SPAN_S:
            t = np.array([x for x, _ in h])
            r = np.array([y for _, y in h])
            slope = -float(np.polyfit(t - t[0], r, 1)[0])
            if slope > 0:
                self.learnt = slope
                return slope
        return self.learnt if self.learnt is not None else 1.0 / self.endurance_s

    def update(
        self, now: float, reported: float | None, voltage: float | None, airborne: bool
    ) -> BatteryView:
        """Fold in one look at the vehicle (``now`` in vehicle seconds); returns what the GCS believes."""
        why = self._judge(now, reported, voltage, airborne)
        if why is None:
            self.believed, self.believed_at = reported, now
            self.history.append((now, float(reported)))  # type: ignore[arg-type]
            self.distrust = None
            return BatteryView(float(reported), "reported", self.drain())  # type: ignore[arg-type]
        self.distrust = why
        if self.said != why:
            self.said = why
            log.warning(
                "battery not believed: %s%s",
                why,
                "; estimating from flight time" if self.allow_estimate else "",
            )
        if not self.allow_estimate:
            return BatteryView(None, "unknown", self.drain(), why)
        if not airborne and self.believed is None:
            self.believed_at = (
                now  # on the ground with nothing believable: taken to be full when it takes off
            )
        start = self.believed if self.believed is not None else 1.0
        estimate = max(0.0, start - self.drain() * max(0.0, now - self.believed_at)) if airborne else start
        return BatteryView(estimate, "estimate", self.drain(), why)

    def _judge(self, now: float, reported: float | None, voltage: float | None, airborne: bool) -> str | None:
        if reported is None:
            return "no battery reported"
        if not math.isfinite(reported) or not 0.0 <= reported <= 1.0:
            return f"battery reported as {reported!r}"
        last, self.last_report = self.last_report, reported
        if airborne and last is not None and reported > last + JUMP_UP:
            self.distrust = f"battery jumped up in flight ({last:.0%} -> {reported:.0%})"
        if self.distrust is not None and self.distrust.startswith("battery jumped"):
            if airborne:
                return self.distrust
            self.distrust = None  # a swap on the ground is no jump
        if voltage is not None and math.isfinite(voltage) and voltage > 0:
            if self.cells is None and not airborne:
                self.cells = max(1, round(voltage / 3.95))  # at rest on the ground, near full or partly used
            if self.cells:
                implied = soc_of_voltage(voltage / self.cells)
                if (
                    reported - implied > CONTRADICTION
                ):  # more than the voltage says: not staked on (see above)
                    self.contradicted_since = (
                        self.contradicted_since if self.contradicted_since is not None else now
                    )
                    if now - self.contradicted_since >= CONTRADICTION_S:
                        return (
                            f"its voltage ({voltage:.2f} V, {self.cells} cells: {implied:.0%}) contradicts its "
                            f"percentage ({reported:.0%})"
                        )
                else:
                    self.contradicted_since = None
        return None


@dataclass
class Batteries:
    """Every vehicle's :class:`BatteryTrack`, and the lowest battery any airborne vehicle reached."""

    endurance_s: float
    allow_estimate: bool
    tracks: dict[int, BatteryTrack] = field(default_factory=dict)
    views: dict[int, BatteryView] = field(default_factory=dict)
    lowest_airborne: float | None = None

    def learnt(self) -> dict[int, float]:
        """Every drain learnt so far (fraction per vehicle second), for the resume state."""
        return {s: t.learnt for s, t in self.tracks.items() if t.learnt is not None}

    def seed(self, drains: dict[int, float]) -> None:
        """Drains learnt by the GCS's run before a resume: used until this run has learnt its own."""
        for sysid, rate in drains.items():
            if math.isfinite(rate) and rate > 0:
                self._track(sysid).learnt = rate

    def _track(self, sysid: int) -> BatteryTrack:
        track = self.tracks.get(sysid)
        if track is None:
            track = self.tracks[sysid] = BatteryTrack(self.endurance_s, self.allow_estimate)
        return track

    def update(
        self, sysid: int, now: float, reported: float | None, voltage: float | None, airborne: bool
    ) -> BatteryView:
        track = self._track(sysid)
        view = self.views[sysid] = track.update(now, reported, voltage, airborne)
        if airborne and view.remaining is not None:
            self.lowest_airborne = (
                view.remaining if self.lowest_airborne is None else min(self.lowest_airborne, view.remaining)
            )
        return view
