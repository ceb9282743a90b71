"""The station's side tasks for ``gcs serve``, each a coroutine of its own in the TaskGroup: a supervisor that
restarts an operator's bridge, the link watchdog, the log flusher -- and the station's part of the summary.

None of them may end the mission: a bridge's failure is logged and retried, the watchdog only judges links.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Coroutine
from typing import Any

from gcs.fleet.state import Fleet, VehicleClock
from gcs.records import MissionLog, TlogWriter
from gcs.roster import Roster
from vehicles.mavlink.link import MavLink
from vehicles.mavlink.lograte import suppressed_total

log = logging.getLogger("gcs.serve")


async def supervised(name: str, job: Callable[[], Coroutine[Any, Any, None]], pause_s: float = 1.0) -> None:
    """Run a side job until cancelled; if it fails, log and start it again (it must not end the mission)."""
    while True:
        try:
            await job()
            return
        except asyncio.CancelledError:
            raise
        except Exception:
            log.exception("%s failed; restarting it in %.0f s", name, pause_s)
            await asyncio.sleep(pause_s)


async def watchdog(fleet: Fleet, link: MavLink, mlog: MissionLog, link_timeout_s: float) -> None:
    """Silent vehicles are lost -- but not for a silence of our own making.  When this process itself
    stalled (the machine was busy: the loop woke us late), the datagrams that queued in the socket
    meanwhile are read first: the round is skipped once, then judged."""
    loop = asyncio.get_running_loop()
    period = min(0.25, link_timeout_s / 4)
    due, skipped = loop.time(), False
    while True:
        late = loop.time() - due
        if late > period and not skipped:
            skipped = True
            log.debug("watchdog woke %.2f s late: reading the backlog before judging links", late)
        else:
            skipped = False
            fleet.watchdog()
            for sysid, name, silent in link.check_routes():  # one of several links: a warning, not a loss
                mlog.record("route", sysid=sysid, link=name, event="silent" if silent else "heard")
        due = loop.time() + period
        await asyncio.sleep(period)


async def flusher(tlog: TlogWriter, mlog: MissionLog, period_s: float = 0.5) -> None:
    """Both logs reach the disk twice a second: a killed GCS loses at most that much."""
    while True:
        await asyncio.sleep(period_s)
        tlog.flush()
        mlog.flush()


def station_summary(
    link: MavLink, roster: Roster, vclock: VehicleClock, fleet: Fleet, forwarder: Any | None
) -> dict[str, Any]:
    """The station's part of summary.json: the links, the routes, the roster, the clock, who rebooted and
    where each vehicle's detections came from (per component, and the links it spoke on)."""
    out: dict[str, Any] = {
        "link": {k: v for k, v in vars(link.stats).items() if k != "per_sysid_rx"},
        "routes": {
            str(s): link.routes_of(s)
            for s in sorted(link.peers)
            if link.mission_sysids is None or s in link.mission_sysids
        },
        "roster": roster.summary(),
        "log_lines_suppressed": suppressed_total(),
        "vehicle_clock": vclock.report(),
    }
    if forwarder is not None:
        out["forward"] = forwarder.report()
    out["reboots"] = {str(v.sysid): v.reboots for v in fleet.vehicles.values() if v.reboots}
    out["detection_sources"] = {
        str(v.sysid): {
            str(c): {
                "detections": n,
                "links": [r["link"] for r in link.routes_of(v.sysid) if c in r["components"]],
            }
            for c, n in sorted(v.detection_sources.items())
        }
        for v in fleet.vehicles.values()
        if v.detection_sources
    }
    return out
