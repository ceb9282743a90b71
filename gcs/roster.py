"""The vehicles of a mission, by name: which heard sysids the mission may command and plan with.

Why: without it the mission takes the lowest sysids it hears, so anything that speaks MAVLink on
the port -- a stray vehicle, a spoofer -- can be drafted into the plan.  With ``[gcs] vehicles``
(sysid, optionally the AUTOPILOT_VERSION uid) only those are flown; every other sysid is watched
and reported (``summary.json`` "roster"), never commanded or planned with.

Two devices under one sysid -- two addresses (the link's SYSID CONFLICT) or two AUTOPILOT_VERSION
uids (the state's UID_CONFLICT), or a uid other than the configured one -- stop the mission's use of
that sysid: it is *blocked* until an operator decides (:meth:`Roster.resolve`), because no program
can tell which of the two is the real vehicle.  A sysid already flying stays in the mission (taking
a vehicle in the air out of the plan hands it to its failsafe); the link keeps routing to the
address that owned the sysid first and drops the newcomer, and the conflict is logged and reported.

Pure bookkeeping plus one small asyncio job (:meth:`Roster.identify`, asking the named vehicles
for their uid before the mission chooses); the mission calls :meth:`Roster.eligible` where it
picks its vehicles.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from gcs.fleet.state import Event, Fleet, VehicleState

if TYPE_CHECKING:
    from gcs.config import Config
    from gcs.config_gcs import GcsConfig

log = logging.getLogger("gcs.roster")

AUTOPILOT_VERSION_ID = 148
IDENTIFY_PERIOD_S = 1.0
MAX_WATCHED = 256  # sysids are 8 bits: this bounds the table whatever is heard


@dataclass
class Roster:
    """The named vehicles (empty: any vehicle), the watched ones, and the blocked sysids with their reason."""

    named: dict[int, int | None] = field(default_factory=dict)  # sysid -> required uid (None: any)
    blocked: dict[int, str] = field(default_factory=dict)
    watched: set[int] = field(default_factory=set)
    conflicts: int = 0
    clock: Callable[[], float] = time.monotonic
    on_change: Callable[[str, int, str], None] = lambda what, sysid, why: None

    @classmethod
    def from_config(cls, g: GcsConfig) -> Roster:
        return cls(named={v.sysid: v.uid for v in g.vehicles})  # type: ignore[misc]

    @property
    def open(self) -> bool:
        """No ``[gcs] vehicles``: any heard vehicle may be flown (the old behaviour; conflicts still block)."""
        return not self.named

    # ------------------------------------------------------------ choosing
    def eligible(self, fleet: Fleet, ready: Sequence[int]) -> list[int]:
        """The sysids of ``ready`` (in order) the mission may fly; the others are watched and reported."""
        out = []
        for sysid in ready:
            v = fleet.vehicles.get(sysid)
            why = self._why_not(sysid, v)
            if why is None:
                out.append(sysid)
            elif not why.startswith(("blocked", "uid not reported")):
                self._watch(sysid, why)
        return out

    def why_not(self, sysid: int, v: VehicleState | None) -> str | None:
        """Why ``sysid`` may not fly (None: it may), without watching or blocking it."""
        if sysid in self.blocked:
            return f"blocked: {self.blocked[sysid]}"
        if self.open:
            return None
        if sysid not in self.named:
            return "not in gcs.vehicles"
        want, have = self.named[sysid], None if v is None else v.uid
        if want is None:
            return None
        if have is None:
            return "uid not reported yet"
        return None if have == want else f"uid {have:#x} is not the configured {want:#x}"

    def _why_not(self, sysid: int, v: VehicleState | None) -> str | None:
        """:meth:`why_not`, and another device under a named sysid is blocked for good."""
        why = self.why_not(sysid, v)
        if why is not None and why.startswith("uid ") and "is not the configured" in why:
            self.block(sysid, why)
            return f"blocked: {self.blocked[sysid]}"
        return why

    def may_command(self, sysid: int) -> bool:
        """Whether the GCS may send ``sysid`` anything at all (a request for telemetry included): not a stray
        of a named roster, not blocked."""
        return sysid not in self.blocked and (self.open or sysid in self.named)

    def waiting_for_uid(self, fleet: Fleet) -> list[int]:
        """Named sysids with a required uid, heard, whose uid we do not know yet."""
        return [
            s
            for s, uid in self.named.items()
            if uid is not None
            and s in fleet.vehicles
            and fleet.vehicles[s].uid is None
            and s not in self.blocked
        ]

    # ------------------------------------------------------------ conflicts
    def block(self, sysid: int, why: str) -> None:
        if sysid in self.blocked:
            return
        self.blocked[sysid] = why
        self.conflicts += 1
        self.watched.discard(sysid)
        log.error(
            "sysid %d BLOCKED: %s; the mission will not start flying it until an operator decides", sysid, why
        )
        self.on_change("blocked", sysid, why)

    def resolve(self, sysid: int) -> bool:
        """An operator decided: the sysid may be flown again (returns whether it was blocked)."""
        why = self.blocked.pop(sysid, None)
        if why is not None:
            self.watched.discard(sysid)
            log.warning("sysid %d unblocked by an operator (was: %s)", sysid, why)
            self.on_change("resolved", sysid, why)
        return why is not None

    def on_link_conflict(self, sysid: int, owner: Any, other: Any, moved: bool) -> None:
        """The link saw ``sysid`` from a second address (``moved``: after the owner fell silent)."""
        verb = "moved from" if moved else "also speaks from"
        self.block(sysid, f"two addresses: {other[0]}:{other[1]} {verb} {owner[0]}:{owner[1]}")

    def on_fleet_event(self, event: Event, v: VehicleState) -> None:
        if event is Event.UID_CONFLICT:
            self.block(v.sysid, "two AUTOPILOT_VERSION uids")
        elif event is Event.DISCOVERED and not self.open and v.sysid not in self.named:
            self._watch(v.sysid, "not in gcs.vehicles")

    def _watch(self, sysid: int, why: str) -> None:
        if sysid not in self.watched and sysid not in self.blocked and len(self.watched) < MAX_WATCHED:
            self.watched.add(sysid)
            log.warning("sysid %d heard but not flown: %s (watched, never commanded)", sysid, why)
            self.on_change("watched", sysid, why)

    # ------------------------------------------------------------ identify
    async def identify(self, fleet: Fleet, request: Callable[[int], Any]) -> None:
        """Ask every named vehicle whose uid the config requires for AUTOPILOT_VERSION, until it answers.

        ``request(sysid)`` sends the request (returns an awaitable or None); failures are retried.
        """
        while True:
            for sysid in self.waiting_for_uid(fleet):
                try:
                    result = request(sysid)
                    if asyncio.iscoroutine(result) or isinstance(result, asyncio.Future):
                        await result
                except Exception as exc:  # noqa: BLE001 - a vehicle that does not answer is asked again
                    log.info("sysid %d: AUTOPILOT_VERSION not received yet (%s)", sysid, exc)
            await asyncio.sleep(IDENTIFY_PERIOD_S)

    def summary(self) -> dict[str, Any]:
        return {
            "named": {str(s): (None if u is None else f"{u:#x}") for s, u in self.named.items()},
            "watched": sorted(self.watched),
            "blocked": {str(s): why for s, why in self.blocked.items()},
            "conflicts": self.conflicts,
        }


def check_roster(cfg: Config) -> list[str]:
    """Problems of ``[gcs] vehicles`` against the mission (one line each; empty when fine)."""
    named = cfg.gcs.vehicles
    if named and len(named) < cfg.mission.mavs:
        return [f"gcs.vehicles: {len(named)} vehicle(s) named, but mission.mavs = {cfg.mission.mavs}"]
    return []
