"""The mission's accounts: the resume state journalled after each step, and the summary over every run.

A mixin of :class:`gcs.mission.flight.Mission`: what it writes down (``state`` records that ``--resume``
reads, gcs/mission/journal.py) and what it reports at the end (``summary.json``), kept apart from how it
flies.  After a resume the counters add the journal's earlier runs to this one's.
"""

from __future__ import annotations

import logging

from gcs.mission.journal import STATE_KIND

log = logging.getLogger("gcs.mission")


class MissionAccounts:
    """Mixed into the Mission (whose attributes it reads); no state of its own."""

    def _resumed_dt(self, vehicle_time: float) -> float:
        """The first resumed step predicts over the vehicles' own time since the journalled step (the crash
        included); a clock that went back (a reboot) or is unknown falls back to one nominal step."""
        was = self.resumed_from.vehicle_time if self.resumed_from is not None else None
        if was is not None and vehicle_time > was:
            return round(vehicle_time - was, 3)
        log.warning(
            "resumed: vehicle time %.1f s not after the journal's %s: predicting one nominal step",
            vehicle_time,
            was,
        )
        return self.cfg.mission.step_seconds

    def journal_now(self) -> None:
        """The resume state again, the relief having changed who is where (a launch, a return, a join)."""
        if self._journalled is not None:
            self._journal(*self._journalled)

    def _journal(self, t: int, vehicle_time: float) -> None:
        """The resume state after step ``t`` (gcs/mission/journal.py): written after its step record."""
        self._journalled = (t, vehicle_time)
        snap = self.planner.snapshot()
        self.record(
            STATE_KIND,
            config_hash=self.config_hash,
            step=t,
            steps=self.cfg.mission.steps,
            sysids=[v.sysid for v in self.vehicles],
            uids={v.sysid: v.state.uid for v in self.vehicles},
            nodes=dict(self.nodes),
            out_of_plan=dict(self.out_of_plan),
            vehicle_time=vehicle_time,
            counters=self._counters(),
            relief=dict(self.relief.state),
            slot_of=dict(self.slot),
            drain_per_s=self.relief.batteries.learnt(),
            **snap,
        )

    def _counters(self) -> dict[str, float | int | None]:
        """The summary's running counters over every run of the mission (earlier runs: from the journal)."""
        before = self.counters_before
        mon = self.monitor.summary()
        now: dict[str, float | int | None] = {
            "detections": self.buffer.used,
            "setpoints_expired": sum(s.expired_count for s in self.streams.streams.values()),
            "fence_clamps": self.commander.clamps,
            "safety_holds": self.commander.holds,
            "safety_unresolved_ticks": self.commander.unresolved,
            "time_below_separation_s": mon["time_below_separation_s"],
            "separation_events": mon["separation_events"],
        }
        out = {k: (v or 0) + (before.get(k) or 0) for k, v in now.items()}
        seps = [
            x
            for x in (mon["min_measured_separation_m"], before.get("min_measured_separation_m"))
            if x is not None
        ]
        out["min_measured_separation_m"] = min(seps) if seps else None
        return out

    def summary(self) -> dict:
        """The mission's summary; after ``--resume`` it covers every run: ``steps``, ``believed_g`` and the
        counters add the journal's (earlier runs, up to their last journalled step) to this run's."""
        mon = self.monitor.summary()
        total = self._counters()
        resumed = (
            None
            if self.resumed_from is None
            else {
                "runs": (self.resume_journal.runs if self.resume_journal is not None else 1)
                + 1,  # the journal's starts + this one
                "from_step": self.resumed_from.step + 1,
                "taken_back": sorted(set(self.slot) - self.stay_out),
                "stayed_out": sorted(self.stay_out),
                "earlier_runs": self.counters_before,
            }
        )
        out = {
            "steps": self.planner.steps,
            "believed_g": self.planner.believed_g_mean,
            "vehicles": [v.sysid for v in self.vehicles],
            "lost": sorted(v.sysid for v in self.vehicles if not self.alive(v.sysid)),
            "left_plan": {str(s): why for s, why in sorted(self.out_of_plan.items())},
            "detections": self.buffer.used,
            "setpoints_expired": sum(s.expired_count for s in self.streams.streams.values()),
            "fence_clamps": self.commander.clamps,
            "onboard": {str(k): r.as_record() for k, r in self.onboard.items()},
            "safety_holds": self.commander.holds,
            "safety_unresolved_ticks": self.commander.unresolved,
            "min_clearance_m": mon["min_measured_separation_m"],
            **mon,
            "inbound_dropped": dict(self.fleet.inbound.dropped),
            "failure": self.failure,
            "end_reason": self.end_reason,
            **self.relief.summary(),
            "resumed": resumed,
        }
        if resumed is not None:
            out.update(
                {
                    k: total[k]
                    for k in (
                        "detections",
                        "setpoints_expired",
                        "fence_clamps",
                        "safety_holds",
                        "safety_unresolved_ticks",
                        "time_below_separation_s",
                        "separation_events",
                        "min_measured_separation_m",
                    )
                }
            )
            out["min_clearance_m"] = total["min_measured_separation_m"]
        return out
