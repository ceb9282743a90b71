"""What operators may do to a running mission (the MQTT bridge and the live map call these).

A mixin of :class:`gcs.mission.flight.Mission`, typed against :class:`gcs.mission.host.MissionHost`:
each command is valid or refused with the reason (:class:`OperatorRefused`), recorded, and takes
effect at the mission's next step boundary (pause) or at once (the end).
"""

from __future__ import annotations

import logging

from gcs.mission.host import MissionHost
from gcs.mission.outcome import OperatorRefused

log = logging.getLogger("gcs.mission")


class OperatorCommands:
    def pause(self: MissionHost) -> None:
        """Stop planning at the next step boundary; the vehicles hold (streamed) where they are."""
        self._refuse_if_ending("pause")
        self.paused = True
        log.warning("operator: pause")
        self.record("operator", verb="pause", step=self.step)

    def resume(self: MissionHost) -> None:
        self._refuse_if_ending("resume")
        if not self.paused:
            raise OperatorRefused("the mission is not paused")
        self.paused = False
        log.warning("operator: resume")
        self.record("operator", verb="resume", step=self.step)

    def set_alpha(self: MissionHost, alpha: float) -> None:
        """Change the planner's alpha; the next planning step uses it."""
        if not 0.0 <= alpha <= 1.0:
            raise OperatorRefused(f"alpha = {alpha}: must be in [0, 1]")
        self._refuse_if_ending("set_alpha")
        self.planner.alpha = float(alpha)
        log.warning("operator: alpha = %s", alpha)
        self.record("operator", verb="set_alpha", alpha=float(alpha), step=self.step)

    def operator_end(self: MissionHost, action: str) -> None:
        """End the mission now: ``land`` (descend, LAND) or ``return`` (RTL) every vehicle."""
        self._refuse_if_ending("land" if action == "land" else "rtl")
        self.end_action = "land" if action == "land" else "return"
        self.paused = False
        self.record("operator", verb=action, step=self.step)
        self.request_end(f"operator: {'land' if action == 'land' else 'rtl'}")

    def unblock(self: MissionHost, sysid: int) -> None:
        """An operator decided a blocked sysid (two addresses or uids, a wrong uid) may be flown again.

        It is only eligible again: a mission still waiting for its vehicles may now choose it; one
        already flying does not add it.
        """
        if not self.roster.resolve(sysid):
            why = (
                "not blocked" if sysid not in self.roster.watched else "watched, not named in [gcs] vehicles"
            )
            raise OperatorRefused(f"unblock: sysid {sysid} is {why}")
        log.warning("operator: unblock sysid %d", sysid)
        self.record("operator", verb="unblock", sysid=sysid, step=self.step)

    def _refuse_if_ending(self: MissionHost, verb: str) -> None:
        if self.end_reason is not None or self.phase == "done":
            raise OperatorRefused(f"{verb}: the mission is already ending ({self.end_reason or 'done'})")
