"""What a vehicle does without us: its failsafe parameters, read, compared with the mission's policy, fixed.

When the ground station is gone (crashed, out of range, killed), each autopilot falls back on its
own parameters.  Field ground stations (QGroundControl's pre-flight checks, Skybrush's fence
upload) make sure those are right *before* take-off; so do we.  The mission states a policy in
flavour-free words ("on GCS loss: hold, then land after 10 s"); :func:`expected_params` turns it
into each flavour's parameter names and values; :func:`check` reads them over MAVLink's parameter
protocol, and either sets what differs (PARAM_SET, then the PARAM_VALUE the vehicle answers with is
the read-back) or leaves it and reports a table (:func:`format_table`), as the operator chose.

Encodings (mavlink.io/en/services/parameter.html): PX4 sends integer parameters *bytewise* inside
the float of PARAM_VALUE; ArduPilot casts them to float.  Both are handled here.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass, replace
from typing import Literal

from vehicles.protocols import deadlines
from vehicles.protocols.commands import Requester
from vehicles.protocols.exchange import ask

log = logging.getLogger("gcs.failsafe")

Action = Literal["hold", "land", "rtl"]
FailsafeFlavour = Literal["px4", "ardupilot"]

# MAV_PARAM_TYPE
UINT8, INT8, UINT16, INT16, UINT32, INT32, UINT64, INT64, REAL32, REAL64 = range(1, 11)
_BYTEWISE_FORMAT = {UINT8: "<B3x", INT8: "<b3x", UINT16: "<H2x", INT16: "<h2x", UINT32: "<I", INT32: "<i"}

# PX4 (src/modules/commander, navigator): enumeration values per action.
PX4_NAV_DLL_ACT = {"hold": 1, "rtl": 2, "land": 3}
PX4_COM_OBL_RC_ACT = {"rtl": 3, "land": 4, "hold": 5}
PX4_GF_ACTION = {"hold": 2, "rtl": 3, "land": 5}
# ArduCopter (4.0 and later): FS_GCS_ENABLE 1 RTL, 5 land; FENCE_ACTION 1 RTL-or-land, 2 land, 4 brake-or-land.
ARDU_FS_GCS_ENABLE = {"rtl": 1, "land": 5, "hold": 7}  # 7: brake, or land
ARDU_FENCE_ACTION = {"rtl": 1, "land": 2, "hold": 4}
ARDU_FENCE_TYPE_ALT_MAX_POLYGON = 1 | 4
# Firmware limits, version by version (the source and the SITL of each: docs/open-world.md):
# * FS_GCS_TIMEOUT and GUID_TIMEOUT exist from ArduCopter 4.1 on (ardupilot PR #15785); before, the GCS
#   failsafe fires after a fixed 5 s and a GUIDED *position* target never expires (the vehicle holds there);
# * FS_GCS_ENABLE has no "land" before 4.0 (3.5: 1 RTL -- landing at once within 5 m of home -- or 2), and no
#   "brake or land" (7) before 4.1 (4.0 reads 7 as RTL); FENCE_ACTION has only 0 (report) and 1 (RTL or
#   land) before 4.0.
ARDU_FIXED_GCS_TIMEOUT_S = 5.0
Version = tuple[int, int, int]


def sw_version(flight_sw_version: int) -> Version | None:
    """AUTOPILOT_VERSION.flight_sw_version (0xMMmmpptt) -> (major, minor, patch); None when it sent none (0)."""
    if not flight_sw_version:
        return None
    return (flight_sw_version >> 24 & 0xFF, flight_sw_version >> 16 & 0xFF, flight_sw_version >> 8 & 0xFF)


@dataclass(frozen=True)
class Policy:
    """The mission's failsafe policy, in the words of the config's ``[gcs.failsafe]``."""

    on_gcs_loss: Action = "land"
    gcs_loss_timeout_s: float = 10.0
    on_offboard_loss: Action = "hold"
    offboard_loss_timeout_s: float = 1.0
    on_fence_breach: Action = "hold"
    on_low_battery: Action = "land"  # the autopilot's own backstop below the GCS's planned returns
    low_battery: float = 0.15
    critical_battery: float = 0.07
    low_cell_volts: float = 3.5  # ArduCopter's own BATT_LOW_VOLT default (10.5 V) over its 3S, a cell
    critical_cell_volts: float = 3.4


# PX4 COM_LOW_BAT_ACT (v1.14): 0 warning, 2 land at critical, 3 return at critical (land at emergency).
PX4_COM_LOW_BAT_ACT = {"hold": 0, "land": 2, "rtl": 3}
# ArduCopter BATT_FS_LOW_ACT / 3.5 FS_BATT_ENABLE: 0 none, 1 land, 2 RTL.
ARDU_BATT_FS = {"hold": 0, "land": 1, "rtl": 2}
# Its voltage thresholds (BATT_LOW_VOLT 10.5 V, BATT_CRT_VOLT 0 = off; 3.5: FS_BATT_VOLTAGE 10.5 V) are one pack's,
# a 3S: an action set for the mAh backstop arms them too, and 10.5 V lands a 2S at once and never a 6S.  So they are
# set per cell, the cells counted from the voltage the vehicle reports on the ground (SYS_STATUS).  3.5 V a cell
# at rest is ~5 % on a LiPo curve; compared raw (BATT_FS_VOLTSRC 0), under a hover's sag of ~0.1 V a cell, ~10 %
# (and for BATT_LOW_TIMER's 10 s): below the GCS's reserve, a backstop for a current sensor that lies.
# The cells are counted at a full cell's voltage, so never more than the pack has (a partly used 4S or larger may
# count one fewer): a threshold too high would land the vehicle at once, one too low only leaves the mAh backstop.
# One cell more passes where the voltage allows it (3.5 V a cell): a --resume in the air, its pack partly used,
# keeps the thresholds its pre-flight set on the full pack.
NO_VOLTAGE = (0, 65535)  # SYS_STATUS.voltage_battery: no battery monitor
FULL_CELL_V = 4.2  # a LiPo cell full (LiHV: 4.35, still under half a cell more up to 13S)
CELL_LOW_V = 3.5  # a LiPo cell near empty
STATUS_WAIT = (
    3  # parameter timeouts a vehicle's next SYS_STATUS may take (its stream: 2 Hz and more once asked)
)


@dataclass(frozen=True)
class Expected:
    """One parameter the policy needs: its name, value, MAV_PARAM_TYPE and tolerance.

    ``limit`` says what this firmware does instead where it cannot do what the policy asks -- it has no
    such parameter (``present`` False: not even asked for), or no such value (``value`` is then its
    nearest) -- and the policy's ``firmware_limits`` decides whether that may fly.
    """

    name: str
    value: float
    kind: int
    why: str
    bits: bool = False  # a bitmask: the vehicle's value must have (at least) these bits set
    at_least: bool = False  # a bound: the vehicle's value may be larger (a wider circle fence, say)
    limit: str | None = None
    present: bool = True
    of_capacity: bool = (
        False  # ``value`` is a fraction of the vehicle's BATT_CAPACITY (mAh): resolved on reading
    )
    per_cell: bool = (
        False  # ``value`` is volts a cell, times the cells of the vehicle's pack: resolved on reading
    )
    also: tuple[float, ...] = ()  # other values that pass as the policy (never set: ``value`` is)

    @property
    def is_int(self) -> bool:
        return self.kind not in (REAL32, REAL64)

    def matches(self, actual: float) -> bool:
        if self.also and any(replace(self, value=v, also=()).matches(actual) for v in self.also):
            return True
        if self.bits:
            return math.isfinite(actual) and (round(actual) & round(self.value)) == round(self.value)
        if self.at_least:
            return math.isfinite(actual) and actual >= self.value - 1e-3 * max(1.0, abs(self.value))
        if self.is_int:
            return math.isfinite(actual) and round(actual) == round(self.value)
        return math.isfinite(actual) and abs(actual - self.value) <= 1e-3 * max(1.0, abs(self.value))


@dataclass(frozen=True)
class Check:
    """The outcome for one parameter: what we wanted, what the vehicle has, and what we did."""

    expected: Expected
    actual: float | None  # None: the vehicle has no such parameter (or never answered)
    fixed: bool = False
    limits_accepted: bool = False  # [gcs.failsafe] firmware_limits = "accept"

    @property
    def as_policy(self) -> bool:
        """The vehicle's value is the one wanted (or, for a parameter its firmware lacks, nothing to read)."""
        if not self.expected.present:
            return True
        return self.actual is not None and self.expected.matches(self.actual)

    @property
    def ok(self) -> bool:
        return self.as_policy and (self.expected.limit is None or self.limits_accepted)


def expected_params(
    flavour: FailsafeFlavour,
    policy: Policy,
    ceiling_m: float,
    gcs_sysid: int,
    version: Version | None = None,
    circle_m: float | None = None,
) -> list[Expected]:
    """The parameters (name, value) that make a vehicle of ``flavour`` (firmware ``version``) follow ``policy``;
    ``circle_m``: the radius an ArduPilot circle fence needs to clear the whole field from any home in it."""
    p = policy
    if flavour == "px4":
        return [
            Expected("COM_OF_LOSS_T", p.offboard_loss_timeout_s, REAL32, "offboard setpoints lost after"),
            Expected(
                "COM_OBL_RC_ACT",
                PX4_COM_OBL_RC_ACT[p.on_offboard_loss],
                INT32,
                f"offboard lost: {p.on_offboard_loss}",
            ),
            Expected("COM_DL_LOSS_T", float(round(p.gcs_loss_timeout_s)), INT32, "GCS heartbeat lost after"),
            Expected("NAV_DLL_ACT", PX4_NAV_DLL_ACT[p.on_gcs_loss], INT32, f"GCS lost: {p.on_gcs_loss}"),
            Expected(
                "GF_ACTION", PX4_GF_ACTION[p.on_fence_breach], INT32, f"fence breached: {p.on_fence_breach}"
            ),
            Expected("GF_MAX_VER_DIST", ceiling_m, REAL32, "ceiling above home"),
            Expected("BAT_LOW_THR", p.low_battery, REAL32, "low battery (the GCS's returns come before)"),
            Expected("BAT_CRIT_THR", p.critical_battery, REAL32, "critical battery"),
            Expected(
                "COM_LOW_BAT_ACT",
                PX4_COM_LOW_BAT_ACT[p.on_low_battery],
                INT32,
                f"battery low: {p.on_low_battery} (a backstop)",
            ),
        ]
    if flavour == "ardupilot":
        return _ardupilot(p, ceiling_m, gcs_sysid, version, circle_m)
    raise ValueError(f"no failsafe parameters known for flavour {flavour!r}")


def _ardupilot(
    p: Policy, ceiling_m: float, gcs_sysid: int, version: Version | None, circle_m: float | None = None
) -> list[Expected]:
    name = "ArduCopter" + ("" if version is None else " {}.{}.{}".format(*version))
    before = lambda v: version is not None and version < v
    fs_gcs, fs_limit = ARDU_FS_GCS_ENABLE[p.on_gcs_loss], None
    if before((4, 0, 0)) and p.on_gcs_loss != "rtl":
        fs_gcs, fs_limit = (
            1,
            f"{name} has no {p.on_gcs_loss} on GCS loss: RTL (1), which lands at once within 5 m of home",
        )
    elif before((4, 1, 0)) and p.on_gcs_loss == "hold":
        fs_gcs, fs_limit = 5, f"{name} cannot hold on GCS loss (7 is RTL there): land (5) instead"
    fence, fence_limit = ARDU_FENCE_ACTION[p.on_fence_breach], None
    if before((4, 0, 0)) and p.on_fence_breach != "rtl":
        fence, fence_limit = 1, f"{name} has only RTL-or-land (1) on a fence breach"
    out = [
        Expected("FS_GCS_ENABLE", fs_gcs, INT8, f"GCS lost: {p.on_gcs_loss}", limit=fs_limit),
        Expected("SYSID_MYGCS", float(gcs_sysid), INT16, "the only sysid whose heartbeat counts"),
        Expected("FENCE_ENABLE", 1.0, INT8, "fence enforced on board"),
        Expected(
            "FENCE_TYPE",
            float(ARDU_FENCE_TYPE_ALT_MAX_POLYGON),
            INT8,
            "ceiling and polygon (bits 1, 4)",
            bits=True,
        ),
        Expected("FENCE_ALT_MAX", ceiling_m, REAL32, "ceiling above home"),
        Expected("FENCE_ACTION", fence, INT8, f"fence breached: {p.on_fence_breach}", limit=fence_limit),
    ]
    if circle_m is not None:
        # FENCE_TYPE's circle (bit 2, on by default) stays on, but wide enough: ArduCopter refuses a guided
        # destination outside it without a word (ERR NAVIGATION DEST_OUTSIDE_FENCE in its dataflash log only),
        # and 4.0.7's 150 m default cuts a 360 m field -- measured on its SITL
        out.append(
            Expected("FENCE_RADIUS", circle_m, REAL32, "circle fence: around the whole field", at_least=True)
        )
    if before((4, 0, 0)):
        out += [
            Expected(
                "FS_BATT_ENABLE",
                ARDU_BATT_FS[p.on_low_battery],
                INT8,
                f"battery low: {p.on_low_battery} (a backstop)",
            ),
            Expected("FS_BATT_MAH", p.low_battery, REAL32, "low battery: remaining mAh", of_capacity=True),
            Expected("FS_BATT_VOLTAGE", p.low_cell_volts, REAL32, "low battery: volts", per_cell=True),
        ]
    else:
        out += [
            Expected(
                "BATT_FS_LOW_ACT",
                ARDU_BATT_FS[p.on_low_battery],
                INT8,
                f"battery low: {p.on_low_battery} (a backstop)",
            ),
            Expected("BATT_LOW_MAH", p.low_battery, REAL32, "low battery: remaining mAh", of_capacity=True),
            Expected("BATT_FS_CRT_ACT", ARDU_BATT_FS["land"], INT8, "battery critical: land"),
            Expected(
                "BATT_CRT_MAH",
                p.critical_battery,
                REAL32,
                "critical battery: remaining mAh",
                of_capacity=True,
            ),
            Expected("BATT_LOW_VOLT", p.low_cell_volts, REAL32, "low battery: volts", per_cell=True),
            Expected(
                "BATT_CRT_VOLT", p.critical_cell_volts, REAL32, "critical battery: volts", per_cell=True
            ),
        ]
    if before((4, 1, 0)):
        fixed = ARDU_FIXED_GCS_TIMEOUT_S
        out.append(
            Expected(
                "FS_GCS_TIMEOUT",
                fixed,
                REAL32,
                "GCS heartbeat lost after",
                present=False,
                limit=None
                if p.gcs_loss_timeout_s == fixed
                else f"{name} has no FS_GCS_TIMEOUT: its GCS failsafe fires after a fixed {fixed:g} s "
                f"(policy {p.gcs_loss_timeout_s:g} s)",
            )
        )
        held = p.on_offboard_loss == "hold"
        out.append(
            Expected(
                "GUID_TIMEOUT",
                p.offboard_loss_timeout_s,
                REAL32,
                "guided targets lost after",
                present=False,
                limit=None
                if held
                else f"{name} has no GUID_TIMEOUT: a vehicle whose position targets stop holds at the "
                f"last one (policy: {p.on_offboard_loss})",
            )
        )
    else:
        out.append(Expected("FS_GCS_TIMEOUT", p.gcs_loss_timeout_s, REAL32, "GCS heartbeat lost after"))
        out.append(Expected("GUID_TIMEOUT", p.offboard_loss_timeout_s, REAL32, "guided targets lost after"))
    return out


def decode(flavour: FailsafeFlavour, kind: int, raw: float) -> float:
    """PARAM_VALUE.param_value -> the parameter's value."""
    if flavour == "px4" and kind in _BYTEWISE_FORMAT:
        fmt = _BYTEWISE_FORMAT[kind]
        return float(struct.unpack(fmt, struct.pack("<f", raw))[0])
    return float(raw)


def encode(flavour: FailsafeFlavour, kind: int, value: float) -> float:
    """The value -> PARAM_SET.param_value."""
    if flavour == "px4" and kind in _BYTEWISE_FORMAT:
        fmt = _BYTEWISE_FORMAT[kind]
        return float(struct.unpack("<f", struct.pack(fmt, round(value)))[0])
    return float(value)


def _param_name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


# Tries per parameter exchange: PX4 and ArduPilot stay silent for a parameter they do not have, so silence is
# "absent" only after enough tries that a 20 %-each-way lossy link (64 % per round trip) almost never fakes it.
PARAM_RETRIES = 8


async def read_param(
    req: Requester,
    sysid: int,
    name: str,
    flavour: FailsafeFlavour,
    compid: int = 1,
    timeout_s: float = 1.0,
    retries: int = PARAM_RETRIES,
) -> tuple[float, int] | None:
    """(value, MAV_PARAM_TYPE) of ``name`` on the vehicle, or None when it never answers (no such parameter)."""
    d = req.link.dialect
    msg = d.MAVLink_param_request_read_message(sysid, compid, name.encode(), -1)
    answer = await _ask(req, sysid, msg, name, timeout_s, retries)
    if answer is None:
        return None
    kind = int(answer.param_type)
    return decode(flavour, kind, float(answer.param_value)), kind


async def set_param(
    req: Requester,
    sysid: int,
    exp: Expected,
    flavour: FailsafeFlavour,
    kind: int | None = None,
    compid: int = 1,
    timeout_s: float = 1.0,
    retries: int = PARAM_RETRIES,
) -> float | None:
    """PARAM_SET ``exp``; returns the value the vehicle answers with (its read-back), None if it never does."""
    d = req.link.dialect
    kind = exp.kind if kind is None else kind
    msg = d.MAVLink_param_set_message(
        sysid, compid, exp.name.encode(), encode(flavour, kind, exp.value), kind
    )
    answer = await _ask(req, sysid, msg, exp.name, timeout_s, retries)
    if answer is None:
        return None
    return decode(flavour, int(answer.param_type), float(answer.param_value))


async def _ask(
    req: Requester, sysid: int, msg: object, name: str, timeout_s: float, retries: int
) -> object | None:
    """The PARAM_VALUE of ``name`` in answer to ``msg`` (a read or a set), or None after silence."""
    return await ask(
        req, sysid, msg, "PARAM_VALUE", lambda m: _param_name(m.param_id) == name, timeout_s, retries
    )


async def check(
    req: Requester,
    sysid: int,
    expected: list[Expected],
    flavour: FailsafeFlavour,
    fix: bool,
    timeout_s: float = 1.0,
    accept_limits: bool = False,
) -> list[Check]:
    """Read every expected parameter the firmware has; with ``fix``, set those that differ and read them back."""
    out: list[Check] = []
    capacity = None
    status = (
        req.expect(sysid, "SYS_STATUS") if any(e.per_cell for e in expected) else None
    )  # (before any ask)
    try:
        if any(e.of_capacity for e in expected):
            got = await read_param(req, sysid, "BATT_CAPACITY", flavour, timeout_s=timeout_s)
            capacity = got[0] if got is not None and got[0] > 0 else None
        volts = None if status is None else await _pack_volts(status, STATUS_WAIT * timeout_s)
    finally:
        if status is not None:
            status.cancel()
    for exp in expected:
        if exp.per_cell:
            if volts is None:  # no voltage measured: no voltage failsafe can fire, nothing to set
                out.append(
                    Check(
                        replace(exp, present=False, why=f"{exp.why}: the vehicle reports no battery voltage"),
                        None,
                        limits_accepted=accept_limits,
                    )
                )
                continue
            cells = max(1, round(volts / FULL_CELL_V))
            more = (round(exp.value * (cells + 1), 2),) if volts >= CELL_LOW_V * (cells + 1) else ()
            exp = replace(
                exp,
                value=round(exp.value * cells, 2),
                also=more,
                why=f"{exp.why} ({exp.value:g} V a cell, {cells} cells at {volts:.2f} V)",
            )
        if exp.of_capacity:
            if capacity is None:  # no capacity to take a fraction of: nothing to check it against
                out.append(
                    Check(
                        replace(
                            exp,
                            value=exp.value,
                            present=False,
                            limit="no BATT_CAPACITY: the low-battery mAh cannot be derived",
                        ),
                        None,
                        limits_accepted=accept_limits,
                    )
                )
                continue
            exp = replace(
                exp, value=round(exp.value * capacity), why=f"{exp.why} ({exp.value:.0%} of {capacity:g})"
            )
        if not exp.present:  # this firmware has no such parameter: its built-in behaviour is in exp.limit
            out.append(Check(exp, None, limits_accepted=accept_limits))
            continue
        got = await read_param(req, sysid, exp.name, flavour, timeout_s=timeout_s)
        if got is None:
            out.append(Check(exp, None, limits_accepted=accept_limits))
            continue
        value, kind = got
        if exp.matches(value) or not fix:
            out.append(Check(exp, value, limits_accepted=accept_limits))
            continue
        after = await set_param(req, sysid, exp, flavour, kind=kind, timeout_s=timeout_s)
        log.info(
            "sysid %d: %s %g -> %s (%s)",
            sysid,
            exp.name,
            value,
            "no answer" if after is None else f"{after:g}",
            exp.why,
        )
        out.append(
            Check(exp, after, fixed=after is not None and exp.matches(after), limits_accepted=accept_limits)
        )
    return out


async def _pack_volts(status: object, timeout_s: float) -> float | None:
    """The vehicle's battery voltage in its next SYS_STATUS, None without one."""
    try:
        m = await deadlines.wait_for(status, timeout_s)  # type: ignore[arg-type]
    except TimeoutError:
        return None
    volts = int(m.voltage_battery)
    return None if volts in NO_VOLTAGE else volts / 1000.0


def format_table(sysid: int, checks: list[Check]) -> str:
    """A fixed-width table of what differs, what was fixed and what the firmware does instead, for the log
    and the refusal message."""
    rows = [c for c in checks if not c.ok or c.fixed or c.expected.limit is not None]
    if not rows:
        return f"sysid {sysid}: failsafe parameters as configured"
    head = f"sysid {sysid}: failsafe parameters\n  {'parameter':<16} {'wanted':>10} {'vehicle':>10}  status / meaning"
    lines = [head]
    for c in rows:
        exp = c.expected
        actual = "-" if not exp.present else "absent" if c.actual is None else f"{c.actual:g}"
        if exp.limit is not None and c.as_policy:
            status = "FIRMWARE LIMIT, " + ("accepted" if c.limits_accepted else "refused")
            meaning = exp.limit
        else:
            status = "fixed" if c.fixed else ("MISSING" if c.actual is None else "DIFFERS")
            meaning = exp.why
        wanted = "(none)" if not exp.present else f"{exp.value:g}"
        lines.append(f"  {exp.name:<16} {wanted:>10} {actual:>10}  {status}: {meaning}")
    return "\n".join(lines)
