"""Defence in depth: before take-off every vehicle is given the mission's limits to carry itself.

Everything the GCS enforces while it runs (fence, ceiling, what to do when setpoints stop) is
lost the moment the GCS dies.  So, in the pre-flight phase, for every vehicle of the mission:

1. the fence -- the region grown by ``geofence_margin_m`` -- is uploaded as a FENCE mission (or, to an
   ArduPilot without fence missions, by its legacy FENCE_POINT protocol), read back and compared
   (:mod:`vehicles.protocols.fence`, :mod:`vehicles.protocols.mission_protocol`,
   :mod:`gcs.onboard.fence_legacy`); the ceiling goes with the failsafe parameters;
2. the failsafe parameters of its flavour are read and compared with ``[gcs.failsafe]``
   (:mod:`gcs.onboard.failsafe_params`, by firmware version); with ``on_mismatch = "fix"`` the differing
   ones are set and read back, with ``"refuse"`` the vehicle does not fly and the table says why.  Where
   the firmware cannot do what the policy asks (no such parameter, no such action), the table states
   what it does instead and ``firmware_limits`` decides.

A vehicle that refuses the fence, returns another one, or keeps a differing parameter does not
fly: the mission stops in pre-flight (exit 5) with one line per problem.  ``fence = "best_effort"``
lets a stack without FENCE missions (e.g. MAVSDK's server plugins) fly on the GCS's own fence
alone, logged as a warning; ``"off"`` skips the upload.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

from gcs.config_failsafe import FailsafeConfig
from gcs.fleet.state import VehicleState
from gcs.onboard import fence_legacy
from gcs.onboard.failsafe_params import Check, Version, check, expected_params, format_table, sw_version
from vehicles.protocols.commands import Requester
from vehicles.protocols.fence import ToGeodetic, differences, inclusion_fence
from vehicles.protocols.mission_protocol import (
    MISSION_TYPE_FENCE,
    MissionError,
    MissionItem,
    download,
    upload,
)

log = logging.getLogger("gcs.onboard")

TRANSFER_ATTEMPTS = (
    3  # whole fence transfers before a vehicle is refused (each already retries every message)
)
MAV_MISSION_OPERATION_CANCELLED = 15
MAV_PROTOCOL_CAPABILITY_MISSION_FENCE = 16384


@dataclass
class OnboardReport:
    """What one vehicle carries: the fence's state, the parameter checks, and why it may not fly."""

    sysid: int
    flavour: str
    fence: str = "not uploaded"  # "verified", "not carried (best effort): why", "off", or "refused"
    fence_protocol: str = "mission (MISSION_TYPE_FENCE)"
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
            failsafe = (
                "differs"
                if any(not c.ok for c in self.checks)
                else "fixed"
                if any(c.fixed for c in self.checks)
                else "ok"
            )
        return self.fence.split(" (")[0].split(":")[0], failsafe

    def as_record(self) -> dict[str, object]:
        return {
            "sysid": self.sysid,
            "flavour": self.flavour,
            "fence": self.fence,
            "fence_protocol": self.fence_protocol,
            "failsafe": self.failsafe,
            "params": {
                c.expected.name: {
                    "wanted": c.expected.value,
                    "vehicle": c.actual,
                    "fixed": c.fixed,
                    **({"firmware_limit": c.expected.limit} if c.expected.limit else {}),
                }
                for c in self.checks
            },
            "problems": self.problems,
        }


def declares_no_fence(capabilities: int | None) -> bool:
    """Whether a vehicle's AUTOPILOT_VERSION says it has no FENCE missions (None: it sent none, so unknown).

    PX4 and ArduPilot 4.0+ set MAV_PROTOCOL_CAPABILITY_MISSION_FENCE; MAVSDK's server plugins do not (they
    declare MAVLink 2 only, and never answer a fence MISSION_COUNT), nor does ArduCopter 3.5."""
    return capabilities is not None and not capabilities & MAV_PROTOCOL_CAPABILITY_MISSION_FENCE


@dataclass(frozen=True)
class OnboardPolicy:
    """What every vehicle must carry, built once from the config: the fence, the failsafe policy, the ceiling."""

    failsafe: FailsafeConfig
    to_geodetic: ToGeodetic
    length: float
    width: float
    margin: float
    ceiling_m: float  # the vehicles' own ceiling: [gcs] ceiling_m + [gcs.failsafe] ceiling_margin_m
    gcs_sysid: int
    timeout_s: float = 1.0

    def fence(self) -> list[MissionItem]:
        return inclusion_fence(self.to_geodetic, self.length, self.width, self.margin)

    @property
    def circle_m(self) -> float:
        """A circle fence this wide around any home inside the fence holds the whole fence (its diagonal)."""
        return float(math.ceil(math.hypot(self.length + 2 * self.margin, self.width + 2 * self.margin)))

    def inside(self) -> tuple[float, float]:
        """A point inside the fence (its centre): the legacy protocol's return point."""
        lat, lon, _ = self.to_geodetic((self.length / 2, self.width / 2, 0.0))
        return lat, lon


@dataclass(frozen=True)
class Firmware:
    """What the GCS knows of one vehicle's autopilot when it secures it."""

    sysid: int
    flavour: str
    capabilities: int | None = None  # AUTOPILOT_VERSION.capabilities, None if it sent none
    version: Version | None = None

    @classmethod
    def of(cls, state: VehicleState) -> Firmware:
        known = state.uid is not None
        return cls(
            state.sysid,
            state.flavour,
            state.capabilities if known else None,
            sw_version(state.flight_sw_version) if known else None,
        )

    @property
    def legacy_fence(self) -> bool:
        """ArduPilot without declared fence missions (3.5, or unknown): FENCE_POINT, never a fence
        MISSION_COUNT, which 3.5 takes for a mission upload and truncates the mission with."""
        return self.flavour == "ardupilot" and (
            self.capabilities is None or declares_no_fence(self.capabilities)
        )


async def secure(
    req: Requester, fw: Firmware, policy: OnboardPolicy, verify_first: bool = False
) -> OnboardReport:
    """Upload and verify the fence, check (or fix) the failsafe parameters: see the module docstring.

    ``verify_first`` (a resumed mission, the vehicle in the air): the fence on board is read first and
    uploaded again only if it differs; the parameters are only ever written where they differ.
    Under ``fence = "best_effort"`` a vehicle that declares no FENCE missions (and has no legacy fence) is
    not asked for one (three transfers of silence cost 18 s); under ``"required"`` it is asked all the
    same -- a declaration is not a proof, and a refusal must be seen."""
    report = OnboardReport(fw.sysid, fw.flavour)
    await secure_fence(req, fw, policy, report, verify_first)
    await check_failsafes(req, fw, policy, report)
    return report


async def secure_fence(
    req: Requester, fw: Firmware, policy: OnboardPolicy, report: OnboardReport, verify_first: bool
) -> None:
    cfg, sysid = policy.failsafe, fw.sysid
    if cfg.fence == "off":
        report.fence = "off"
        return
    if cfg.fence == "best_effort" and declares_no_fence(fw.capabilities) and not fw.legacy_fence:
        why = "its AUTOPILOT_VERSION declares no FENCE missions (no MAV_PROTOCOL_CAPABILITY_MISSION_FENCE)"
        report.fence = f"not carried (best effort): {why}"
        log.warning("sysid %d: flies on the GCS's fence alone: %s", sysid, why)
        return
    fence, timeout_s = policy.fence(), policy.timeout_s
    if fw.legacy_fence:
        report.fence_protocol = "legacy (FENCE_POINT)"

        async def put() -> None:
            await fence_legacy.upload(req, sysid, fence, policy.inside(), timeout_s=timeout_s)

        async def get() -> list[MissionItem]:
            return await fence_legacy.download(req, sysid, timeout_s=timeout_s)

        compare = fence_legacy.items_of(fence_legacy.points_of(fence, policy.inside()))
    else:

        async def put() -> None:
            await upload(req, sysid, fence, MISSION_TYPE_FENCE, timeout_s=timeout_s)

        async def get() -> list[MissionItem]:
            return await download(req, sysid, MISSION_TYPE_FENCE, timeout_s=timeout_s)

        compare = fence
    diff: list[str] = []
    if verify_first:
        try:
            diff = differences(compare, await get())
        except MissionError as exc:
            diff = [str(exc)]
        if not diff:
            report.fence = "verified (already on board)"
            return
        log.warning("sysid %d: the fence on board differs (%s): uploading it again", sysid, "; ".join(diff))
    for attempt in range(TRANSFER_ATTEMPTS):
        try:
            try:
                await put()
                unconfirmed = None
            except MissionError as exc:
                if not exc.unconfirmed:
                    raise
                unconfirmed = exc  # the final ACK lost: the read-back below says whether it is on board
                log.info("sysid %d: %s; reading the fence back", sysid, exc)
            diff = differences(compare, await get())
            if diff and unconfirmed is not None and attempt + 1 < TRANSFER_ATTEMPTS:
                log.warning(
                    "sysid %d: fence transfer attempt %d failed (%s); again",
                    sysid,
                    attempt + 1,
                    "; ".join(diff),
                )
                continue
            break
        except MissionError as exc:
            diff = [str(exc)]
            # Silence, or the vehicle gave the transfer up (a lossy link): the whole transfer again. A
            # refusal (INVALID, NO_SPACE, UNSUPPORTED, ...) is an answer, and final.
            if exc.result not in (None, MAV_MISSION_OPERATION_CANCELLED) or attempt + 1 == TRANSFER_ATTEMPTS:
                break
            log.warning("sysid %d: fence transfer attempt %d failed (%s); again", sysid, attempt + 1, exc)
    if not diff:
        report.fence = "verified"
    elif cfg.fence == "best_effort":
        report.fence = "not carried (best effort): " + "; ".join(diff)
        log.warning("sysid %d: flies on the GCS's fence alone: %s", sysid, "; ".join(diff))
    else:
        report.fence = "refused"
        report.problems.append(
            f"sysid {sysid}: fence not carried: {'; '.join(diff)} (to fly on the GCS's own "
            'fence alone: [gcs.failsafe] fence = "best_effort")'
        )


async def check_failsafes(req: Requester, fw: Firmware, policy: OnboardPolicy, report: OnboardReport) -> None:
    cfg, sysid, flavour = policy.failsafe, fw.sysid, fw.flavour
    if flavour not in ("px4", "ardupilot"):
        # A stack we know no parameter names of (MAVSDK's server plugins, a home-made autopilot): what it
        # does without us is unknown, and said so in the log and the report rather than guessed.
        log.warning(
            "sysid %d: flavour %s: its failsafe parameters are unknown to the GCS, not checked",
            sysid,
            flavour,
        )
        report.failsafe = "unknown"
        return
    expected = expected_params(
        flavour,  # type: ignore[arg-type]
        cfg.policy(),
        policy.ceiling_m,
        policy.gcs_sysid,
        fw.version,
        circle_m=policy.circle_m,
    )
    report.checks = await check(
        req,
        sysid,
        expected,
        flavour,
        fix=cfg.on_mismatch == "fix",  # type: ignore[arg-type]
        timeout_s=policy.timeout_s,
        accept_limits=cfg.firmware_limits == "accept",
    )
    table = format_table(sysid, report.checks)
    failing = [c for c in report.checks if not c.ok]
    if failing:
        hints = []
        if any(not c.as_policy for c in failing):
            hints.append(
                'set them on the vehicle, or let the GCS do it: [gcs.failsafe] on_mismatch = "fix"'
                if cfg.on_mismatch == "refuse"
                else "the vehicle kept its values or has no such parameter"
            )
        if any(c.as_policy and c.expected.limit for c in failing):
            hints.append(
                "to fly with what this firmware does instead: [gcs.failsafe] firmware_limits = "
                '"accept", or choose the policy it has (on_gcs_loss, on_fence_breach, ...)'
            )
        report.problems.append(f"{table}\n  ({'; '.join(hints)})")
    elif any(c.fixed or c.expected.limit for c in report.checks):
        log.warning("%s", table)
    else:
        log.info("%s", table)
