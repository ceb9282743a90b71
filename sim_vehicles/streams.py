"""When each message goes out: one interval per message on simulated time, set per message or per group.

Why apart from the builders (:mod:`sim_vehicles.telemetry`): PX4 streams to any link from boot, while
ArduPilot streams nothing but HEARTBEAT until a ground station asks -- per message (SET_MESSAGE_INTERVAL)
or per stream group (REQUEST_DATA_STREAM, which sets the rate of every message of its group, as
ArduCopter 4 does, and leaves the messages of no group alone).  Either way the result is one interval
per message, so one schedule serves every flavour and the vehicle only asks it what is due.
"""

from __future__ import annotations

from collections.abc import Iterable

ALL_STREAMS = 0  # MAV_DATA_STREAM_ALL


class Schedule:
    """Message id -> interval (simulated s; None = off) and when it is next due."""

    def __init__(self, rates: dict[int, float], groups: Iterable[tuple[int, tuple[int, ...]]] = ()) -> None:
        self.default_rates = dict(rates)
        self.groups = dict(groups)
        self.intervals: dict[int, float | None] = {}
        self.next_due: dict[int, float] = {}
        for msgid, hz in rates.items():
            self.set_rate(msgid, hz, 0.0)

    def set_rate(self, msgid: int, hz: float | None, now: float) -> None:
        """``msgid`` at ``hz`` (None or <= 0: off), the first one at once."""
        self.intervals[msgid] = None if hz is None or hz <= 0 else 1.0 / hz
        self.next_due[msgid] = now

    def set_interval_us(self, msgid: int, interval_us: float, now: float) -> None:
        """SET_MESSAGE_INTERVAL: -1 (any negative) off, 0 the default rate, else that interval."""
        if interval_us < 0:
            self.set_rate(msgid, None, now)
        elif interval_us == 0:
            self.set_rate(msgid, self.default_rates.get(msgid), now)
        else:
            self.set_rate(msgid, 1e6 / interval_us, now)

    def interval_us(self, msgid: int) -> int:
        """GET_MESSAGE_INTERVAL's answer: the interval, -1 if off, 0 if never scheduled."""
        if msgid not in self.intervals:
            return 0
        interval = self.intervals[msgid]
        return -1 if interval is None else int(interval * 1e6)

    def request_group(self, stream_id: int, hz: float, start: bool, now: float) -> bool:
        """REQUEST_DATA_STREAM: every message of the group (0: of every group) at ``hz``; stopped when ``hz``
        is 0 or ``start`` false.  False if the flavour has no such group (nothing changes)."""
        ids = [m for g, msgs in self.groups.items() if stream_id in (ALL_STREAMS, g) for m in msgs]
        for msgid in ids:
            self.set_rate(msgid, hz if start else None, now)
        return bool(ids)

    def due(self, now: float) -> list[int]:
        """The messages due at ``now``, each then rescheduled (a late one moves on, never bursts)."""
        out = []
        for msgid, interval in self.intervals.items():
            if interval is None or now + 1e-9 < self.next_due[msgid]:
                continue
            due = self.next_due[msgid] + interval
            self.next_due[msgid] = due if due > now else now + interval
            out.append(msgid)
        return out
