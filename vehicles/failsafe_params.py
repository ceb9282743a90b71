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
from dataclasses import dataclass
from typing import Literal

from vehicles.commands import Requester
from vehicles.exchange import ask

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
# ArduCopter: FS_GCS_ENABLE 1 RTL, 5 land, 7 brake-or-land; FENCE_ACTION 1 RTL-or-land, 2 land, 4 brake-or-land.
ARDU_FS_GCS_ENABLE = {"rtl": 1, "land": 5, "hold": 7}
ARDU_FENCE_ACTION = {"rtl": 1, "land": 2, "hold": 4}
ARDU_FENCE_TYPE_ALT_MAX_POLYGON = 1 | 4


@dataclass(frozen=True)
class Policy:
    """The mission's failsafe policy, in the words of the config's ``[gcs.failsafe]``."""

    on_gcs_loss: Action = "land"
    gcs_loss_timeout_s: float = 10.0
    on_offboard_loss: Action = "hold"
    offboard_loss_timeout_s: float = 1.0
    on_fence_breach: Action = "hold"


@dataclass(frozen=True)
class Expected:
    """One parameter the policy needs: its name, value, MAV_PARAM_TYPE and tolerance."""

    name: str
    value: float
    kind: int
    why: str
    bits: bool = False  # a bitmask: the vehicle's value must have (at least) these bits set


    @property
    def is_int(self) -> bool:
        return self.kind not in (REAL32, REAL64)

    def matches(self, actual: float) -> bool:
        if self.bits:
            return math.isfinite(actual) and (round(actual) & round(self.value)) == round(self.value)
        if self.is_int:
            return math.isfinite(actual) and round(actual) == round(self.value)
        return math.isfinite(actual) and abs(actual - self.value) <= 1e-3 * max(1.0, abs(self.value))


@dataclass(frozen=True)
class Check:
    """The outcome for one parameter: what we wanted, what the vehicle has, and what we did."""

    expected: Expected
    actual: float | None  # None: the vehicle has no such parameter (or never answered)
    fixed: bool = False

    @property
    def ok(self) -> bool:
        return self.actual is not None and self.expected.matches(self.actual)


def expected_params(flavour: FailsafeFlavour, policy: Policy, ceiling_m: float, gcs_sysid: int) -> list[Expected]:
    """The parameters (name, value) that make a vehicle of ``flavour`` follow ``policy``."""
    p = policy
    if flavour == "px4":
        return [
            Expected("COM_OF_LOSS_T", p.offboard_loss_timeout_s, REAL32, "offboard setpoints lost after"),
            Expected("COM_OBL_RC_ACT", PX4_COM_OBL_RC_ACT[p.on_offboard_loss], INT32,
                     f"offboard lost: {p.on_offboard_loss}"),
            Expected("COM_DL_LOSS_T", float(round(p.gcs_loss_timeout_s)), INT32, "GCS heartbeat lost after"),
            Expected("NAV_DLL_ACT", PX4_NAV_DLL_ACT[p.on_gcs_loss], INT32, f"GCS lost: {p.on_gcs_loss}"),
            Expected("GF_ACTION", PX4_GF_ACTION[p.on_fence_breach], INT32, f"fence breached: {p.on_fence_breach}"),
            Expected("GF_MAX_VER_DIST", ceiling_m, REAL32, "ceiling above home"),
        ]
    if flavour == "ardupilot":
        return [
            Expected("FS_GCS_ENABLE", ARDU_FS_GCS_ENABLE[p.on_gcs_loss], INT8, f"GCS lost: {p.on_gcs_loss}"),
            Expected("FS_GCS_TIMEOUT", p.gcs_loss_timeout_s, REAL32, "GCS heartbeat lost after"),
            Expected("SYSID_MYGCS", float(gcs_sysid), INT16, "the only sysid whose heartbeat counts"),
            Expected("FENCE_ENABLE", 1.0, INT8, "fence enforced on board"),
            Expected("FENCE_TYPE", float(ARDU_FENCE_TYPE_ALT_MAX_POLYGON), INT8, "ceiling and polygon (bits 1, 4)",
                     bits=True),
            Expected("FENCE_ALT_MAX", ceiling_m, REAL32, "ceiling above home"),
            Expected("FENCE_ACTION", ARDU_FENCE_ACTION[p.on_fence_breach], INT8,
                     f"fence breached: {p.on_fence_breach}"),
            Expected("GUID_TIMEOUT", p.offboard_loss_timeout_s, REAL32, "guided targets lost after"),
        ]
    raise ValueError(f"no failsafe parameters known for flavour {flavour!r}")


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


async def read_param(req: Requester, sysid: int, name: str, flavour: FailsafeFlavour, compid: int = 1,
                     timeout_s: float = 1.0, retries: int = PARAM_RETRIES) -> tuple[float, int] | None:
    """(value, MAV_PARAM_TYPE) of ``name`` on the vehicle, or None when it never answers (no such parameter)."""
    d = req.link.dialect
    msg = d.MAVLink_param_request_read_message(sysid, compid, name.encode(), -1)
    answer = await _ask(req, sysid, msg, name, timeout_s, retries)
    if answer is None:
        return None
    kind = int(answer.param_type)
    return decode(flavour, kind, float(answer.param_value)), kind


async def set_param(req: Requester, sysid: int, exp: Expected, flavour: FailsafeFlavour, kind: int | None = None,
                    compid: int = 1, timeout_s: float = 1.0, retries: int = PARAM_RETRIES) -> float | None:
    """PARAM_SET ``exp``; returns the value the vehicle answers with (its read-back), None if it never does."""
    d = req.link.dialect
    kind = exp.kind if kind is None else kind
    msg = d.MAVLink_param_set_message(sysid, compid, exp.name.encode(), encode(flavour, kind, exp.value), kind)
    answer = await _ask(req, sysid, msg, exp.name, timeout_s, retries)
    if answer is None:
        return None
    return decode(flavour, int(answer.param_type), float(answer.param_value))


async def _ask(req: Requester, sysid: int, msg: object, name: str, timeout_s: float, retries: int) -> object | None:
    """The PARAM_VALUE of ``name`` in answer to ``msg`` (a read or a set), or None after silence."""
    return await ask(req, sysid, msg, "PARAM_VALUE", lambda m: _param_name(m.param_id) == name, timeout_s, retries)


async def check(req: Requester, sysid: int, expected: list[Expected], flavour: FailsafeFlavour, fix: bool,
                timeout_s: float = 1.0) -> list[Check]:
    """Read every expected parameter; with ``fix``, set those that differ and read them back."""
    out: list[Check] = []
    for exp in expected:
        got = await read_param(req, sysid, exp.name, flavour, timeout_s=timeout_s)
        if got is None:
            out.append(Check(exp, None))
            continue
        value, kind = got
        if exp.matches(value) or not fix:
            out.append(Check(exp, value))
            continue
        after = await set_param(req, sysid, exp, flavour, kind=kind, timeout_s=timeout_s)
        log.info("sysid %d: %s %g -> %s (%s)", sysid, exp.name, value, "no answer" if after is None else f"{after:g}",
                 exp.why)
        out.append(Check(exp, after, fixed=after is not None and exp.matches(after)))
    return out


def format_table(sysid: int, checks: list[Check]) -> str:
    """A fixed-width table of what differs (and what was fixed), for the log and the refusal message."""
    rows = [c for c in checks if not c.ok or c.fixed]
    if not rows:
        return f"sysid {sysid}: failsafe parameters as configured"
    head = f"sysid {sysid}: failsafe parameters\n  {'parameter':<16} {'wanted':>10} {'vehicle':>10}  status / meaning"
    lines = [head]
    for c in rows:
        actual = "absent" if c.actual is None else f"{c.actual:g}"
        status = "fixed" if c.fixed else ("MISSING" if c.actual is None else "DIFFERS")
        lines.append(f"  {c.expected.name:<16} {c.expected.value:>10g} {actual:>10}  {status}: {c.expected.why}")
    return "\n".join(lines)
