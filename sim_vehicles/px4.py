"""PX4's conventions that a ground station relies on: flight-mode encoding and parameter names.

Why emulate one flavour exactly: QGroundControl, MAVSDK and MAVProxy decide how to talk to a
vehicle from HEARTBEAT.autopilot, and then read its mode from PX4's custom_mode encoding
(main mode in bits 16-23, sub mode in bits 24-31) and its settings by PX4's parameter names.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

# --- custom_mode: main modes (px4_custom_mode.h) and AUTO sub modes
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
)
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION, SUB_AUTO_RTL, SUB_AUTO_LAND = (
    1,
    2,
    3,
    4,
    5,
    6,
)

# MAV_MODE_FLAG bits
FLAG_CUSTOM_MODE_ENABLED = 1
FLAG_AUTO_ENABLED = 4
FLAG_GUIDED_ENABLED = 8
FLAG_STABILIZE_ENABLED = 16
FLAG_SAFETY_ARMED = 128


class Mode(enum.Enum):
    """The flight modes this emulator flies, with their PX4 (main, sub) encoding."""

    HOLD = (MAIN_AUTO, SUB_AUTO_LOITER)
    TAKEOFF = (MAIN_AUTO, SUB_AUTO_TAKEOFF)
    LAND = (MAIN_AUTO, SUB_AUTO_LAND)
    RTL = (MAIN_AUTO, SUB_AUTO_RTL)
    OFFBOARD = (MAIN_OFFBOARD, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (sub << 24) | (main << 16)

    def base_mode(self, armed: bool) -> int:
        flags = FLAG_CUSTOM_MODE_ENABLED | FLAG_AUTO_ENABLED | FLAG_GUIDED_ENABLED | FLAG_STABILIZE_ENABLED
        return flags | (FLAG_SAFETY_ARMED if armed else 0)


def decode_mode(main: int, sub: int) -> Mode | None:
    """The mode a DO_SET_MODE / SET_MODE asks for, or None if this emulator does not fly it."""
    for mode in Mode:
        if mode.value == (main, sub):
            return mode
    if main == MAIN_AUTO and sub == 0:  # some clients send AUTO without a sub mode: PX4 picks LOITER
        return Mode.HOLD
    return None


def custom_mode_parts(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


# --- parameters
REAL32, INT32 = 9, 6  # MAV_PARAM_TYPE


@dataclass(frozen=True)
class ParamSpec:
    """One PX4 parameter: its type, valid range and the emulator config field it defaults from."""

    name: str
    kind: int  # REAL32 or INT32
    low: float
    high: float
    field: str | None  # EmulatorConfig attribute, or None for a fixed value
    default: float = 0.0
    allowed: tuple[int, ...] | None = None  # for enumerations
    scale: float = 1.0  # the parameter is the config field times this (ArduPilot's cm/s from m/s)


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("COM_OF_LOSS_T", REAL32, 0.0, 600.0, "offboard_loss_timeout"),
    ParamSpec("COM_DL_LOSS_T", INT32, 1, 3600, "datalink_loss_timeout"),
    ParamSpec("NAV_DLL_ACT", INT32, 0, 3, "datalink_loss_action", allowed=(0, 1, 2, 3)),
    ParamSpec("COM_OBL_RC_ACT", INT32, 0, 7, "offboard_loss_action", allowed=(3, 4, 5)),
    ParamSpec("COM_DISARM_LAND", REAL32, 0.0, 600.0, "disarm_after_land"),
    ParamSpec("MPC_XY_VEL_MAX", REAL32, 0.1, 100.0, "max_speed_xy"),
    ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 0.1, 50.0, "max_speed_up"),
    ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 0.1, 50.0, "max_speed_down"),
    ParamSpec("MPC_ACC_HOR_MAX", REAL32, 0.1, 50.0, "max_accel_xy"),
    ParamSpec("MPC_ACC_UP_MAX", REAL32, 0.1, 50.0, "max_accel_z"),
    ParamSpec("MPC_YAWRAUTO_MAX", REAL32, 1.0, 720.0, "max_yaw_rate_deg"),
    ParamSpec("MPC_LAND_SPEED", REAL32, 0.1, 20.0, "land_speed"),
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 0.1, 10_000.0, "takeoff_altitude"),
    ParamSpec("RTL_RETURN_ALT", REAL32, 0.0, 10_000.0, "rtl_return_altitude"),
    ParamSpec("GF_MAX_HOR_DIST", REAL32, 0.0, 1e6, "fence_max_distance"),
    ParamSpec("GF_MAX_VER_DIST", REAL32, 0.0, 1e5, None),  # filled from the resolved ceiling
    ParamSpec("GF_ACTION", INT32, 1, 5, "fence_action", allowed=(1, 2, 3, 5)),
    ParamSpec("BAT_LOW_THR", REAL32, 0.0, 0.99, "battery_low"),
    ParamSpec("BAT_CRIT_THR", REAL32, 0.0, 0.99, "battery_critical"),
    # PX4 v1.14's battery failsafe (used as such with the realistic battery, sim_vehicles.battery_failsafe)
    # and what its pack is
    ParamSpec("BAT_EMERGEN_THR", REAL32, 0.0, 0.99, None),  # emulator.battery_emergency
    ParamSpec("COM_LOW_BAT_ACT", INT32, 0, 3, "battery_low_action", allowed=(0, 2, 3)),
    ParamSpec("BAT1_CAPACITY", REAL32, -1.0, 100_000.0, "battery_capacity_mah"),
    ParamSpec("BAT1_N_CELLS", INT32, 1, 14, "battery_cells"),
    ParamSpec("MAV_SYS_ID", INT32, 1, 255, None),  # read back only: the fleet assigns sysids
)
PARAM_INDEX = {p.name: i for i, p in enumerate(PARAMS)}
# The pack is the emulator's: its size is read back, not set (a GCS that wants another pack configures one).
READ_ONLY = {"MAV_SYS_ID", "BAT1_CAPACITY", "BAT1_N_CELLS", "BATT_CAPACITY"}


def encode_value(kind: int, value: float) -> float:
    """PARAM_VALUE.param_value as PX4 sends it: integers bytewise inside the float's four bytes."""
    if kind == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(kind: int, raw: float) -> float:
    """Inverse of :func:`encode_value` for PARAM_SET."""
    if kind == INT32:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


def param_id(raw: str | bytes) -> str:
    """PARAM_*.param_id is a NUL-padded 16-byte string."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]
