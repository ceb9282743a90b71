"""Defence in depth: before take-off every vehicle is given the mission's limits to carry itself.

Everything the GCS enforces while it runs (fence, ceiling, what to do when setpoints stop) is
lost the moment the GCS dies.  So, in the pre-flight phase, for every vehicle of the mission:

1. the fence -- the region grown by ``geofence_margin_m`` -- is uploaded as a FENCE mission, read
   back and compared (:mod:`vehicles.fence`, :mod:`vehicles.mission_protocol`); the ceiling goes
   with the failsafe parameters;
2. the failsafe parameters of its flavour are read and compared with ``[gcs.failsafe]``
   (:mod:`vehicles.failsafe_params`); with ``on_mismatch = "fix"`` the differing ones are set and
   read back, with ``"refuse"`` the vehicle does not fly and the table says why.

A vehicle that refuses the fence, returns another one, or keeps a differing parameter does not
fly: the mission stops in pre-flight (exit 5) with one line per problem.  ``fence = "best_effort"``
lets a stack without FENCE missions (e.g. MAVSDK's server plugins) fly on the GCS's own fence
alone, logged as a warning; ``"off"`` skips the upload.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from gcs.config_failsafe import FailsafeConfig
from vehicles.commands import Requester
from vehicles.failsafe_params import Check, check, expected_params, format_table
from vehicles.fence import ToGeodetic, differences, inclusion_fence
from vehicles.mission_protocol import MISSION_TYPE_FENCE, MissionError, download, upload

log = logging.getLogger("gcs.onboard")

TRANSFER_ATTEMPTS = 3  # whole fence transfers before a vehicle is refused (each already retries every message)
MAV_MISSION_OPERATION_CANCELLED = 15
MAV_PROTOCOL_CAPABILITY_MISSION_FENCE = 16384

@dataclass
class OnboardReport:
    """What one vehicle carries: the fence's state, the parameter checks, and why it may not fly."""

    sysid: int
    flavour: str
    fence: str = "not uploaded"  # "verified", "not carried (best effort): why", "off", or "refused"
    failsafe: str = "checked"  # "checked" (see checks), or "unknown" for a flavour without a parameter table
    checks: list[Check] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def states(self) -> tuple[str, str]:
        """(fence, failsafe) in a word each, for the status view, MQTT and the map.

        fence: verified, not carried, off, refused; failsafe: ok, fixed, differs, unknown.
        """
        failsafe = self.failsafe
        if failsafe == "checked":
            failsafe = ("differs" if any(not c.ok for c in self.checks)
                        else "fixed" if any(c.fixed for c in self.checks) else "ok")
        return self.fence.split(" (")[0].split(":")[0], failsafe

    def as_record(self) -> dict[str, object]:
        return {
            "sysid": self.sysid, "flavour": self.flavour, "fence": self.fence, "failsafe": self.failsafe,
            "params": {c.expected.name: {"wanted": c.expected.value, "vehicle": c.actual, "fixed": c.fixed}
                       for c in self.checks},
            "problems": self.problems,
        }


def declares_no_fence(capabilities: int | None) -> bool:
    """Whether a vehicle's AUTOPILOT_VERSION says it has no FENCE missions (None: it sent none, so unknown).

    PX4 and ArduPilot set MAV_PROTOCOL_CAPABILITY_MISSION_FENCE; MAVSDK's server plugins do not (they
    declare MAVLink 2 only, and never answer a fence MISSION_COUNT)."""
    return capabilities is not None and not capabilities & MAV_PROTOCOL_CAPABILITY_MISSION_FENCE


async def secure(req: Requester, sysid: int, flavour: str, cfg: FailsafeConfig, to_geodetic: ToGeodetic,
                 length: float, width: float, margin: float, ceiling_m: float, gcs_sysid: int,
                 timeout_s: float = 1.0, verify_first: bool = False,
                 capabilities: int | None = None) -> OnboardReport:
    """Upload and verify the fence, check (or fix) the failsafe parameters: see the module docstring.

    ``verify_first`` (a resumed mission, the vehicle in the air): the fence on board is read first and
    uploaded again only if it differs; the parameters are only ever written where they differ.
    ``capabilities`` (AUTOPILOT_VERSION's, None if it sent none): under ``fence = "best_effort"`` a vehicle
    that declares no FENCE missions is not asked for one (three transfers of silence cost 18 s); under
    ``"required"`` it is asked all the same -- a declaration is not a proof, and a refusal must be seen."""
    report = OnboardReport(sysid, flavour)
    if cfg.fence == "off":
        report.fence = "off"
    elif cfg.fence == "best_effort" and declares_no_fence(capabilities):
        why = "its AUTOPILOT_VERSION declares no FENCE missions (no MAV_PROTOCOL_CAPABILITY_MISSION_FENCE)"
        report.fence = f"not carried (best effort): {why}"
        log.warning("sysid %d: flies on the GCS's fence alone: %s", sysid, why)
    else:
        fence = inclusion_fence(to_geodetic, length, width, margin)
        if verify_first:
            try:
                on_board = differences(fence, await download(req, sysid, MISSION_TYPE_FENCE, timeout_s=timeout_s))
            except MissionError as exc:
                on_board = [str(exc)]
            if not on_board:
                report.fence = "verified (already on board)"
            else:
                log.warning("sysid %d: the fence on board differs (%s): uploading it again", sysid, "; ".join(on_board))
        for attempt in range(0 if report.fence.startswith("verified") else TRANSFER_ATTEMPTS):
            try:
                try:
                    await upload(req, sysid, fence, MISSION_TYPE_FENCE, timeout_s=timeout_s)
                    unconfirmed = None
                except MissionError as exc:
                    if not exc.unconfirmed:
                        raise
                    unconfirmed = exc  # the final ACK lost: the read-back below says whether it is on board
                    log.info("sysid %d: %s; reading the fence back", sysid, exc)
                diff = differences(fence, await download(req, sysid, MISSION_TYPE_FENCE, timeout_s=timeout_s))
                if diff and unconfirmed is not None and attempt + 1 < TRANSFER_ATTEMPTS:
                    log.warning("sysid %d: fence transfer attempt %d failed (%s); again", sysid, attempt + 1,
                                "; ".join(diff))
                    continue
                break
            except MissionError as exc:
                diff = [str(exc)]
                # Silence, or the vehicle gave the transfer up (a lossy link): the whole transfer again. A
                # refusal (INVALID, NO_SPACE, UNSUPPORTED, ...) is an answer, and final.
                if exc.result not in (None, MAV_MISSION_OPERATION_CANCELLED) or attempt + 1 == TRANSFER_ATTEMPTS:
                    break
                log.warning("sysid %d: fence transfer attempt %d failed (%s); again", sysid, attempt + 1, exc)
        if report.fence.startswith("verified"):
            pass
        elif not diff:
            report.fence = "verified"
        elif cfg.fence == "best_effort":
            report.fence = "not carried (best effort): " + "; ".join(diff)
            log.warning("sysid %d: flies on the GCS's fence alone: %s", sysid, "; ".join(diff))
        else:
            report.fence = "refused"
            report.problems.append(f"sysid {sysid}: fence not carried: {'; '.join(diff)}")
    if flavour not in ("px4", "ardupilot"):
        # A stack we know no parameter names of (MAVSDK's server plugins, a home-made autopilot): what it
        # does without us is unknown, and said so in the log and the report rather than guessed.
        log.warning("sysid %d: flavour %s: its failsafe parameters are unknown to the GCS, not checked",
                    sysid, flavour)
        report.failsafe = "unknown"
        return report
    expected = expected_params(flavour, cfg.policy(), ceiling_m, gcs_sysid)  # type: ignore[arg-type]
    report.checks = await check(req, sysid, expected, flavour, fix=cfg.on_mismatch == "fix",  # type: ignore[arg-type]
                                timeout_s=timeout_s)
    table = format_table(sysid, report.checks)
    if any(not c.ok for c in report.checks):
        hint = ("set them on the vehicle, or let the GCS do it: [gcs.failsafe] on_mismatch = \"fix\""
                if cfg.on_mismatch == "refuse" else "the vehicle kept its values or has no such parameter")
        report.problems.append(f"{table}\n  ({hint})")
    elif any(c.fixed for c in report.checks):
        log.warning("%s", table)
    else:
        log.info("%s", table)
    return report
