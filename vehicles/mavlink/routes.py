"""A vehicle as the link knows it: one route per link it is heard on, and which route to use.

Pure bookkeeping (times in, choices out): the link (:mod:`vehicles.mavlink.link`) feeds it every accepted
frame's sequence number; it estimates each route's recent loss from the gaps and picks the best live
route for commands and setpoints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from vehicles.mavlink.hostport import Address


@dataclass
class Route:
    """One way to a vehicle: a link and, on UDP, the address the vehicle speaks from there."""

    link: str
    address: Address | None
    last_heard: float
    frames: int = 0
    lost: float = 0.0  # sequence gaps, exponentially forgotten (per about 200 frames)
    last_seq: dict[int, int] = field(default_factory=dict)  # compid -> last sequence number
    silent: bool = False  # reported silent (and not heard since)
    components: dict[int, float] = field(default_factory=dict)  # compid -> when it was last heard here

    def heard(self, seq: int, compid: int, now: float) -> None:
        self.last_heard = now
        self.components[compid] = now
        last = self.last_seq.get(compid)
        gap = 0 if last is None else (seq - last - 1) % 256
        self.last_seq[compid] = seq
        decay = 0.995
        self.frames = self.frames + 1
        self.lost = self.lost * decay + (gap if gap < 128 else 0)

    @property
    def loss(self) -> float:
        """Estimated share of frames lost on this route recently (0..1)."""
        window = min(self.frames, 200)
        return 0.0 if window == 0 else min(1.0, self.lost / (window + self.lost))


@dataclass
class Peer:
    """A vehicle (sysid) as the link knows it: its routes, one per link it was heard on."""

    routes: dict[str, Route]

    @classmethod
    def on(cls, link: str, address: Address | None, now: float) -> Peer:
        return cls({link: Route(link, address, now)})

    @property
    def address(self) -> Address | None:
        """The UDP address of its first UDP route (None if it is heard on serial lines only)."""
        return next((r.address for r in self.routes.values() if r.address is not None), None)

    @property
    def last_heard(self) -> float:
        return max(r.last_heard for r in self.routes.values())

    def best(self, now: float, timeout_s: float, compid: int = 0) -> Route:
        """The live route with the fewest recent losses (then the freshest); the freshest if none is live.

        With ``compid`` (a message's target component) only routes on which that component is heard count,
        when there are any: a vehicle whose camera speaks over another link than its autopilot (a companion
        computer's UDP beside the autopilot's TCP) gets its commands where its autopilot listens."""
        routes = list(self.routes.values())
        if compid:
            carrying = [r for r in routes if compid in r.components]
            if carrying:
                routes = carrying
        live = [r for r in routes if now - r.last_heard <= timeout_s]
        if not live:
            return max(
                routes, key=lambda r: r.components.get(compid, r.last_heard) if compid else r.last_heard
            )
        return min(live, key=lambda r: (round(r.loss, 2), -r.last_heard))

    def live(self, now: float, timeout_s: float) -> list[Route]:
        return [r for r in self.routes.values() if now - r.last_heard <= timeout_s]
