"""How fast the vehicles' clock runs against ours, from evidence no single sender can bend.

Why this matters: every duration the config gives (setpoint expiry, step and command timeouts,
heartbeat period) is in *vehicle* seconds, converted to wall seconds by :attr:`VehicleClock.scale`.
An emulator at ``--speedup 5`` runs at 5; a real autopilot at 1.  A wrong scale is a mission-wide
fault: at 21x (what a MAVSDK-server vehicle's zero ``SYSTEM_TIME.time_boot_ms`` once produced)
every timeout fired twenty times too early.  So the estimate is defensive:

* it hears only what :class:`gcs.fleet.state.Fleet` hands it: the ``time_boot_ms`` of one message
  family (``GLOBAL_POSITION_INT``, which every stack streams and the mission asks for) from the
  autopilot component of each system -- not SYSTEM_TIME, not a camera, not a companion computer;
* zero stamps and stamps that do not go forward are ignored (counted); a forward jump faster than
  :data:`MAX_SCALE` is an outlier and ignored (counted);
* a vehicle's rate is the median of slopes over a window of at least :data:`MIN_SPAN_S` wall
  seconds and :data:`MIN_SAMPLES` stamps (packet delays only ever make single slopes wrong);
* the fleet's scale is the median of the largest group of vehicles whose rates agree within
  :data:`AGREE`; that group must be a strict majority of the vehicles heard, otherwise the clock
  stays *unknown* and the scale stays at its last agreed value (1.0 before any agreement);
* :meth:`follow` narrows the evidence to the vehicles the mission flies (it starts afresh at 1.0):
  the mission waits for the clock of exactly the vehicles it is about to fly, so a rogue sysid with
  a 50x clock next to the fleet -- even one heard alone before the fleet -- changes nobody's timeouts;
* ``fixed`` pins it (``[gcs] vehicle_clock`` / ``--vehicle-clock``): nothing is estimated then.
"""

from __future__ import annotations

import bisect
import logging
import math
import statistics
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

log = logging.getLogger("gcs.clock")

CLOCK_MESSAGE = "GLOBAL_POSITION_INT"  # the one monotonic family the clock (and reboot detection) reads
MIN_SPAN_S = 2.0  # wall seconds of stamps before a vehicle's rate counts
MIN_SAMPLES = 10
WINDOW_S = 20.0  # wall seconds of stamps kept per vehicle
MAX_SAMPLES = 400
STALE_S = 5.0  # a vehicle whose last accepted stamp is older than this no longer votes
MIN_SCALE, MAX_SCALE = 0.05, 100.0  # the bounds of any rate we believe
AGREE = 0.10  # two rates agree when within 10 % of each other
JUMP_SLACK_MS = 10_000.0  # forward jumps beyond MAX_SCALE x elapsed + this are outliers (a stalled sender or
# receiver under load delivers a few seconds at once; an hour in a blink is not that)
RECOMPUTE_S = 0.25  # the scale is recomputed at most this often (it is read in every wait loop)
RATE_REFRESH_S = 1.0  # a vehicle's own rate (a median over WINDOW_S) is recomputed at most this often: at
# 200 vehicles every recompute of all of them blocked the loop for 3.5 ms, four times a second


@dataclass
class ClockSeries:
    """The accepted stamps of one vehicle's clock family, and what was refused."""

    samples: deque[tuple[float, int]] = field(default_factory=lambda: deque(maxlen=MAX_SAMPLES))
    zero: int = 0
    backwards: int = 0
    outliers: int = 0
    _rate: float | None = None
    _rate_at: float = -math.inf

    def rate_at(self, now: float) -> float | None:
        """:meth:`rate`, recomputed at most every :data:`RATE_REFRESH_S` once it exists.

        One more second of staleness in a median over a 20 s window moves no estimate; until the
        evidence suffices (None) it is recomputed every time, so a vehicle's first vote is not delayed.
        """
        if self._rate is None or now - self._rate_at >= RATE_REFRESH_S:
            self._rate, self._rate_at = self.rate(), now
        return self._rate

    @property
    def last(self) -> tuple[float, int] | None:
        return self.samples[-1] if self.samples else None

    def rate(self) -> float | None:
        """Vehicle seconds per wall second, or None until the evidence spans enough time."""
        s = self.samples
        if len(s) < MIN_SAMPLES or s[-1][0] - s[0][0] < MIN_SPAN_S:
            return None
        half = len(s) // 2
        slopes = []
        for i in range(len(s) - half):
            (w0, b0), (w1, b1) = s[i], s[i + half]
            if w1 - w0 > MIN_SPAN_S / 4:
                slopes.append((b1 - b0) / 1000.0 / (w1 - w0))
        if not slopes:
            return None
        return min(MAX_SCALE, max(MIN_SCALE, statistics.median(slopes)))


def agreeing_group(rates: dict[int, float]) -> list[int]:
    """The largest set of sysids whose rates lie within :data:`AGREE` of one of them (ties: nearest 1.0).

    Each candidate centre's group is counted by two bisections in the sorted rates (``r - centre``
    is monotone in ``r``, so the rates that pass ``abs(r - centre) <= AGREE * centre`` are one run of
    the sorted list): O(n log n) where comparing every pair cost 20 ms a round at 200 vehicles.
    """
    ordered = sorted(rates.values())
    best_centre, best_count = None, 0
    for centre in sorted(rates.values(), key=lambda r: abs(math.log(r))):
        tol = AGREE * centre
        lo = bisect.bisect_left(ordered, -tol, key=lambda r, c=centre: r - c)
        hi = bisect.bisect_right(ordered, tol, key=lambda r, c=centre: r - c)
        if hi - lo > best_count:
            best_centre, best_count = centre, hi - lo
            if best_count == len(ordered):
                break  # everyone agrees: no later centre can have a strictly larger group
    if best_centre is None:
        return []
    return sorted(s for s, r in rates.items() if abs(r - best_centre) <= AGREE * best_centre)


class VehicleClock:
    """Vehicle seconds per wall second (see the module docstring for the rules)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic, fixed: float | None = None) -> None:
        if fixed is not None and not (math.isfinite(fixed) and MIN_SCALE <= fixed <= MAX_SCALE):
            raise ValueError(f"vehicle_clock = {fixed}: must be in [{MIN_SCALE}, {MAX_SCALE}]")
        self.clock = clock
        self.fixed = fixed
        self.series: dict[int, ClockSeries] = {}
        self.followed: set[int] | None = None
        self._agreed = 1.0
        self._known = False
        self._computed_at = -math.inf
        self._disagreement_logged = False

    # ------------------------------------------------------------ evidence
    def observe(self, sysid: int, time_boot_ms: int) -> bool:
        """One stamp of the clock family from ``sysid``'s autopilot; False if it was refused."""
        now = self.clock()
        s = self.series.setdefault(sysid, ClockSeries())
        if time_boot_ms <= 0:
            s.zero += 1
            return False
        last = s.last
        if last is not None:
            if time_boot_ms <= last[1]:
                s.backwards += 1
                return False
            if time_boot_ms - last[1] > MAX_SCALE * (now - last[0]) * 1000.0 + JUMP_SLACK_MS:
                s.outliers += 1
                return False
        s.samples.append((now, time_boot_ms))
        while s.samples and now - s.samples[0][0] > WINDOW_S:
            s.samples.popleft()
        return True

    def restart(self, sysid: int) -> None:
        """The vehicle's time base changed (a confirmed reboot): its old stamps say nothing now."""
        self.series[sysid] = ClockSeries()
        self._computed_at = -math.inf

    def follow(self, sysids: Iterable[int] | None) -> None:
        """Only these vehicles' clocks count from now on (the ones the mission flies); None = all."""
        followed = None if sysids is None else set(sysids)
        if followed != self.followed:  # new evidence set: what others agreed on says nothing about it
            self.followed = followed
            self._agreed, self._known, self._disagreement_logged = 1.0, False, False
        self._computed_at = -math.inf

    # ------------------------------------------------------------ estimate
    def rates(self) -> dict[int, float]:
        """Each voting vehicle's rate (followed, fresh, enough evidence)."""
        now = self.clock()
        out = {}
        for sysid, s in self.series.items():
            if self.followed is not None and sysid not in self.followed:
                continue
            last = s.last
            if last is None or now - last[0] > STALE_S:
                continue
            r = s.rate_at(now)
            if r is not None:
                out[sysid] = r
        return out

    def _update(self) -> None:
        now = self.clock()
        if now - self._computed_at < RECOMPUTE_S:
            return
        self._computed_at = now
        rates = self.rates()
        group = agreeing_group(rates) if rates else []
        if rates and 2 * len(group) > len(rates):
            self._agreed = statistics.median(rates[s] for s in group)
            self._known = True
            if len(group) < len(rates) and not self._disagreement_logged:
                self._disagreement_logged = True
                odd = {s: round(r, 2) for s, r in rates.items() if s not in group}
                log.warning(
                    "vehicle clock x%.2f from sysids %s; ignoring disagreeing clocks %s",
                    self._agreed,
                    group,
                    odd,
                )
        else:
            if self._known or (rates and not self._disagreement_logged):
                self._disagreement_logged = True
                log.warning(
                    "vehicle clock unknown: no majority of vehicles agree (%s); keeping x%.2f (to fix it: "
                    "[gcs] vehicle_clock, --vehicle-clock)",
                    {s: round(r, 2) for s, r in rates.items()},
                    self._agreed,
                )
            self._known = False

    @property
    def known(self) -> bool:
        if self.fixed is not None:
            return True
        self._update()
        return self._known

    @property
    def scale(self) -> float:
        if self.fixed is not None:
            return self.fixed
        self._update()
        return self._agreed

    def wall(self, vehicle_seconds: float) -> float:
        """Wall seconds that ``vehicle_seconds`` of vehicle time take."""
        return vehicle_seconds / self.scale

    def report(self) -> dict:
        """What the estimate rests on, for the mission log."""
        return {
            "scale": self.scale,
            "known": self.known,
            "fixed": self.fixed,
            "rates": {str(s): round(r, 4) for s, r in self.rates().items()},
            "refused": {
                str(s): {"zero": c.zero, "backwards": c.backwards, "outliers": c.outliers}
                for s, c in self.series.items()
                if c.zero or c.backwards or c.outliers
            },
        }
