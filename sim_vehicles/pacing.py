"""When the next world tick is due on the wall clock: simulated time dilates, it never skips.

Why: the emulator's failsafes (COM_OF_LOSS_T, COM_DL_LOSS_T) count simulated seconds.  A clock that
catches up after a stall -- the machine busy for 0.3 s at ``--speedup 10`` -- would run 3 simulated
seconds in a burst of back-to-back ticks, during which no ground station can answer, and fire a
failsafe for a silence that never happened from the ground station's point of view.  So after a late
tick the schedule is re-anchored: the world advances by one step and the next step is due one period
later.  Simulated time then runs slower than K for a while (time dilates), and every simulated second
is one the vehicles actually simulated with their sockets served.  Lateness within one tick period is
ordinary scheduling jitter and is caught up, so an idle machine runs at exactly K on average.

Pure: the wall clock is passed in, so the rule is tested without sleeping.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Pacer:
    """The schedule of world ticks at ``speedup`` simulated seconds per wall second.

    ``dt`` is one world step in simulated seconds; tick n ends at simulated time n * dt.
    """

    speedup: float
    dt: float
    wall0: float
    anchor_tick: int = 0
    anchor_wall: float = field(init=False)
    dilations: int = 0  # late ticks after which the schedule was re-anchored
    dilated_wall_s: float = 0.0  # wall seconds the world did not simulate (K x this = simulated time not run)

    def __post_init__(self) -> None:
        self.anchor_wall = self.wall0

    @property
    def period(self) -> float:
        """Wall seconds per world tick."""
        return self.dt / self.speedup

    def due(self, tick: int) -> float:
        """Wall time at which ``tick`` is due on the current schedule."""
        return self.anchor_wall + (tick - self.anchor_tick) * self.period

    def delay(self, tick: int, now: float) -> float:
        """Wall seconds until ``tick`` is due (negative when late)."""
        return self.due(tick) - now

    def start(self, tick: int, now: float) -> float:
        """Tick ``tick`` starts at wall time ``now``; re-anchor when it is more than one period late.

        Returns the wall seconds given up (the lateness; 0 when it is caught up instead).
        """
        late = now - self.due(tick)
        if late <= self.period:
            return 0.0
        self.anchor_tick, self.anchor_wall = (
            tick,
            now,
        )  # this tick counts as on time: the next is due a period on
        self.dilations += 1
        self.dilated_wall_s += late
        return late

    def effective_speed(self, tick: int, now: float) -> float:
        """Simulated seconds per wall second since the start, after ``tick`` ticks."""
        wall = now - self.wall0
        return tick * self.dt / wall if wall > 0 else self.speedup


@dataclass
class SpeedWatch:
    """Says when simulated time runs slower than asked: the speed over windows of ``window`` wall seconds.

    ``check`` returns the window's effective speed when it fell below ``threshold`` x ``speedup`` and
    no warning was given in the last ``quiet`` wall seconds; otherwise None.
    """

    speedup: float
    dt: float
    wall0: float
    window: float = 5.0
    threshold: float = 0.9
    quiet: float = 30.0
    _tick0: int = 0
    _wall_start: float = field(init=False)
    _last_warning: float = float("-inf")
    slowest: float | None = None  # the lowest window speed seen (None until a window completed)

    def __post_init__(self) -> None:
        self._wall_start = self.wall0

    def check(self, tick: int, now: float) -> float | None:
        span = now - self._wall_start
        if span < self.window:
            return None
        speed = (tick - self._tick0) * self.dt / span
        self._tick0, self._wall_start = tick, now
        self.slowest = speed if self.slowest is None else min(self.slowest, speed)
        if speed >= self.threshold * self.speedup or now - self._last_warning < self.quiet:
            return None
        self._last_warning = now
        return speed
