"""Asking an autopilot for OFFBOARD the way PX4 grants it, on a link that loses packets.

PX4 (and the emulator's PX4 flavour) enters OFFBOARD only while a setpoint stream already arrives
("Switching to Offboard denied: no setpoint stream"), and a DENIED is the final answer to that one
command.  The mission used to wait three setpoint periods and ask once.  Under load and 20 % loss
that failed a mission (exit 6): the stream task, running late, had sent a single setpoint when the
command went, that setpoint was lost, and the vehicle said no.  So, for each vehicle:

* ask only once :data:`LEAD_SETPOINTS` setpoints have left for it since we started waiting (at
  20 % independent loss all five are lost with probability 3e-4), or after a deadline of four
  times their nominal time (a stream that cannot be built, e.g. no local origin yet: ask anyway,
  as before);
* after a denial, let as many more go and ask again, :data:`ATTEMPTS` times in all.  A denial for
  another reason (a latched failsafe) is denied again and raised as before.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from gcs.fleet.adapters.base import Vehicle
from vehicles.protocols.commands import CommandDenied

log = logging.getLogger("gcs.mission")

LEAD_SETPOINTS = 5
ATTEMPTS = 3


async def setpoints_out(
    veh: Vehicle, count: int, deadline: float, clock: Callable[[], float], poll_s: float
) -> bool:
    """Wait until ``count`` more setpoints have left for ``veh`` (True) or ``deadline`` passes (False)."""
    target = veh.setpoints_sent + count
    while veh.setpoints_sent < target:
        if clock() >= deadline:
            return False
        await asyncio.sleep(poll_s)  # a poll of the stream task's counter, bounded by the deadline
    return True


async def enter_offboard(
    veh: Vehicle,
    setpoint_hz: float,
    wall: Callable[[float], float],
    clock: Callable[[], float],
    poll_s: float,
) -> None:
    """Switch ``veh`` to OFFBOARD once its stream is flowing; ``wall`` turns vehicle into wall seconds.

    Its setpoint stream must already be wanted (the caller's tick keeps renewing it meanwhile).
    Raises the last :class:`CommandDenied` after :data:`ATTEMPTS` denials, and any other error at once.
    """
    for attempt in range(1, ATTEMPTS + 1):
        deadline = clock() + wall(4.0 * LEAD_SETPOINTS / setpoint_hz)
        if not await setpoints_out(veh, LEAD_SETPOINTS, deadline, clock, poll_s):
            log.warning(
                "sysid %d: fewer than %d setpoints sent before asking for offboard", veh.sysid, LEAD_SETPOINTS
            )
        try:
            await veh.set_mode("offboard")
            return
        except CommandDenied as exc:
            if attempt == ATTEMPTS:
                raise
            log.warning(
                "sysid %d: offboard denied (%s), attempt %d of %d: asking again after %d more setpoints",
                veh.sysid,
                exc,
                attempt,
                ATTEMPTS,
                LEAD_SETPOINTS,
            )
