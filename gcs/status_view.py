"""The operator's live view: one rich table, redrawn a few times a second.

Per vehicle: mode, armed, position (region frame), node, battery, link and its quality, each route
(link) with its recent loss, the fence and failsafe parameters as checked before take-off; above the table the phase,
the step, the targets tracked and the live *believed* g (the GCS cannot know the true g; ``gcs
evaluate`` computes that afterwards from the emulator's ground truth).  Shown only on a terminal
(or when forced); a log file or a pipe gets the log lines instead.
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

if TYPE_CHECKING:
    from gcs.mission.flight import Mission
    from gcs.onboard.limits import OnboardReport
    from vehicles.mavlink.link import MavLink


def render(mission: Mission, link: MavLink) -> Group:
    tracked = int(mission.planner.tracker.seen.sum())
    head = Text(
        f"{mission.phase}   targets tracked {tracked}/{mission.planner.targets}   "
        f"believed g {mission.believed_g:.3f} (mean {mission.planner.believed_g_mean:.3f})   "
        f"clock x{mission.vclock.scale:.1f}   rx {link.stats.rx_messages} tx {link.stats.tx_messages} "
        f"dropped {link.stats.dropped_bad + link.stats.dropped_hijack}",
        style="bold",
    )
    table = Table(expand=False)
    for col in (
        "sysid",
        "adapter",
        "mode",
        "armed",
        "x",
        "y",
        "z",
        "node",
        "battery",
        "home in",
        "link",
        "quality",
        "routes",
        "fence",
        "failsafe",
    ):
        table.add_column(col, justify="right")
    for veh in mission.vehicles:
        s = veh.state
        p = mission.position(s.sysid)
        mode = veh.mode_name() if hasattr(veh, "mode_name") else ("offboard" if veh.in_offboard() else "-")
        table.add_row(
            str(s.sysid),
            veh.name,
            mode,
            "yes" if s.armed else "no",
            *(f"{c:.1f}" for c in (p if p is not None else (float("nan"),) * 3)),
            str(mission.nodes.get(s.sysid, "-")),
            *battery_text(mission.relief.vehicle_report(s.sysid), s.battery_remaining),
            s.link.value,
            f"{s.link_quality:.0%}",
            routes_text(link.routes_of(s.sysid)),
            *onboard_text(mission.onboard.get(s.sysid)),
        )
    return Group(head, table)


def battery_text(relief: dict, reported: float | None) -> tuple[str, str]:
    """``62%`` (``~62%`` when the GCS estimates it) and ``4m10s``: when the GCS will send it home, or its relief
    state (``homing``, ``spare``, ...) when it is not in the plan."""
    b, source = relief["battery"], relief["battery_source"]
    if b is None:
        b, source = reported, "reported"
    charge = "-" if b is None else f"{'~' if source == 'estimate' else ''}{b:.0%}"
    back, state = relief["return_in_s"], relief["relief"]
    if state not in (None, "plan"):
        return charge, state
    if back is None or back == float("inf"):
        return charge, "-"
    return charge, f"{int(back // 60)}m{int(back % 60):02d}s"


def routes_text(routes: list[dict]) -> str:
    """``udp 12% * serial 0%``: each link's recent loss, ``*`` on the one in use, ``!`` on a silent one."""
    return (
        "  ".join(
            f"{r['link'].split()[0]}{'' if r['live'] else '!'} {r['loss']:.0%}{' *' if r['best'] else ''}"
            for r in routes
        )
        or "-"
    )


def onboard_text(report: OnboardReport | None) -> tuple[str, str]:
    """The fence's and the failsafe parameters' state as checked before take-off."""
    return ("-", "-") if report is None else report.states()


async def run_status_view(
    mission: Mission, link: MavLink, console: Console | None = None, hz: float = 4.0
) -> None:
    console = console or Console(stderr=True)
    with Live(render(mission, link), console=console, refresh_per_second=hz, transient=False) as live:
        try:
            while True:
                await asyncio.sleep(1.0 / hz)
                live.update(render(mission, link))
        finally:  # the last frame shows the end state (everyone disarmed), not the one before it
            live.update(render(mission, link), refresh=True)
