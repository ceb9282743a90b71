"""The fate of each datagram crossing one direction of an impaired link -- pure and seeded.

:class:`DirectionModel` is handed the arrival time of a datagram and answers when it leaves
(never, once, or twice).  It owns no clock and no socket, so a test can feed it invented times
and check every decision; the proxy feeds it the event loop's time.

Reproducibility: every datagram consumes exactly :data:`DRAWS` uniform numbers from the
direction's own ``numpy`` stream, whatever the impairment, so the same seed gives the same
decisions for the same sequence of datagrams, and changing one knob (say the loss) leaves the
other draws (which datagrams are reordered, how long each is delayed) where they were -- runs at
two loss levels with one seed differ by the loss alone.

Ordering: a datagram leaves no earlier than the one before it (a radio is a queue, jitter does
not reorder by itself, as with netem over a FIFO); only the ``reorder`` share is held back by
``reorder_gap_s`` so that later datagrams overtake it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from sim_vehicles.netem.impairment import Impairment, Outage

DRAWS = 6  # loss, burst transition, burst loss, delay, reorder, duplicate
UP, DOWN = "up", "down"  # client -> server (vehicle -> GCS), server -> client


class Fate(str, Enum):
    SENT = "sent"
    LOST = "lost"  # independent loss
    BURST = "burst"  # Gilbert-Elliott loss
    OUTAGE = "outage"


@dataclass(frozen=True)
class Decision:
    fate: Fate
    departures: tuple[float, ...] = ()  # when the copies leave (empty: dropped)
    reordered: bool = False

    @property
    def duplicated(self) -> bool:
        return len(self.departures) > 1


@dataclass
class DirectionStats:
    """Counters of one direction, by fate; the CLI writes them with ``--stats``."""

    received: int = 0
    sent: int = 0  # copies that left (duplicates count twice)
    lost: int = 0
    burst: int = 0
    outage: int = 0
    reordered: int = 0
    duplicated: int = 0


def stream(seed: int, direction: str) -> np.random.Generator:
    """The random stream of one direction of a proxy seeded with ``seed``."""
    return np.random.default_rng([int(seed), 0 if direction == UP else 1])


@dataclass
class DirectionModel:
    impairment: Impairment
    rng: np.random.Generator
    stats: DirectionStats = field(default_factory=DirectionStats)
    bad: bool = False  # Gilbert-Elliott state
    last_departure: float = -np.inf
    extra_outages: list[Outage] = field(default_factory=list)  # started at run time (SIGUSR1)

    def in_outage(self, now: float) -> bool:
        return any(o.start_s <= now < o.end_s for o in (*self.impairment.outages, *self.extra_outages))

    def start_outage(self, now: float, duration_s: float) -> Outage:
        o = Outage(start_s=max(now, 0.0), duration_s=duration_s)
        self.extra_outages.append(o)
        return o

    def decide(self, now: float) -> Decision:
        """The fate of a datagram arriving at ``now`` (seconds since the proxy started)."""
        imp, st = self.impairment, self.stats
        u_loss, u_switch, u_burst, u_delay, u_reorder, u_dup = self.rng.random(DRAWS)
        st.received += 1
        burst_lost = False
        if imp.burst is not None:  # the chain moves with every datagram, lost or not
            b = imp.burst
            self.bad = (u_switch >= b.r) if self.bad else (u_switch < b.p)
            burst_lost = u_burst < (b.loss_bad if self.bad else b.loss_good)
        if self.in_outage(now):
            st.outage += 1
            return Decision(Fate.OUTAGE)
        if u_loss < imp.loss:
            st.lost += 1
            return Decision(Fate.LOST)
        if burst_lost:
            st.burst += 1
            return Decision(Fate.BURST)
        t = now + imp.delay_s + imp.jitter_s * (2.0 * u_delay - 1.0)
        reordered = u_reorder < imp.reorder
        if reordered:
            t += imp.reorder_gap_s  # held back; does not hold back the ones behind it
            st.reordered += 1
        else:
            t = max(t, self.last_departure)
            self.last_departure = t
        departures = (t, t) if u_dup < imp.duplicate else (t,)
        st.duplicated += len(departures) - 1
        st.sent += len(departures)
        return Decision(Fate.SENT, departures, reordered)
