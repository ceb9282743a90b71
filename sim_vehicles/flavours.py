"""The autopilot dialects of behaviour the emulator speaks: PX4 (default), ArduCopter, and a generic stack.

Why: a GCS tested only against the autopilot its authors emulate breaks on first contact with
another one.  The physics and the state machine (:mod:`sim_vehicles.autopilot`) are
shared; what differs between stacks is how they say things and a few rules, and that lives here:

* **px4** -- HEARTBEAT.autopilot PX4, custom_mode packs (main, sub); OFFBOARD only while setpoints
  stream and HOLD when they stop (COM_OF_LOSS_T); NAV_TAKEOFF param 7 is AMSL; the data-link
  failsafe is NAV_DLL_ACT after COM_DL_LOSS_T; the battery failsafe's parameters are v1.14's
  (BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR, COM_LOW_BAT_ACT), its rule v1.14's with the realistic
  battery and the flat battery's simple one without (:mod:`sim_vehicles.battery_failsafe`).
* **ardupilot** -- HEARTBEAT.autopilot ARDUPILOTMEGA, ArduCopter's mode numbers (GUIDED 4, LOITER 5,
  RTL 6, LAND 9, BRAKE 17); take-off only when armed *in GUIDED*, param 7 above home, and the
  vehicle stays in GUIDED when it gets there; GUIDED accepts setpoints without a stream and
  GUID_TIMEOUT only stops *velocity* targets (ardupilot #17955: a position target is flown to the
  end); the GCS failsafe is FS_GCS_ENABLE after FS_GCS_TIMEOUT, counting only heartbeats from
  SYSID_MYGCS (ardupilot #1515).  As measured on ArduCopter SITL 4.0.7 and 3.5.7: nothing streams
  but HEARTBEAT until a ground station asks (REQUEST_DATA_STREAM groups, SET_MESSAGE_INTERVAL);
  a NaN in param 5 or 6 of any COMMAND_LONG, or in a used field of a GUIDED target, aborts the
  autopilot (4.0's SITL traps FE_INVALID); a refused mode is UNSUPPORTED and SET_MODE is answered
  for "command" 11; no arming before the EKF uses the GPS ("PreArm: Need 3D Fix", repeated every
  30 s); armed on the ground it disarms after DISARM_DELAY, and LAND disarms at touchdown;
  system_status follows the land detector; speeds are WPNAV_* in cm/s; the local NED frame is the
  EKF origin (home), so HOME_POSITION's x, y, z are 0.  Its battery failsafe is ArduCopter 4's
  (BATT_LOW_VOLT, BATT_LOW_MAH, BATT_FS_LOW_ACT, ...), with either battery; BATTERY_STATUS.time_remaining is 0.
* **generic** -- what a vehicle built on MAVSDK's server plugins looks like: HEARTBEAT.autopilot
  GENERIC, PX4's mode encoding, SYSTEM_TIME with ``time_boot_ms = 0``, NAV_TAKEOFF param 7 read as
  *relative* by COMMAND_LONG (COMMAND_INT's frame is honoured), and no take-off ceiling check of
  its own -- the naive stack the GCS's take-off guard exists for.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sim_vehicles import px4
from sim_vehicles.px4 import INT32, REAL32, Mode, ParamSpec

MAV_AUTOPILOT_GENERIC, MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4 = 0, 3, 12

# ArduCopter flight modes (ArduCopter/mode.h)
AC_STABILIZE, AC_AUTO, AC_GUIDED, AC_LOITER, AC_RTL, AC_LAND, AC_BRAKE = 0, 3, 4, 5, 6, 9, 17
AC_MODES = {
    Mode.HOLD: AC_LOITER,
    Mode.TAKEOFF: AC_GUIDED,
    Mode.LAND: AC_LAND,
    Mode.RTL: AC_RTL,
    Mode.OFFBOARD: AC_GUIDED,
}
AC_DECODE = {
    AC_GUIDED: Mode.OFFBOARD,
    AC_LOITER: Mode.HOLD,
    AC_BRAKE: Mode.HOLD,
    AC_RTL: Mode.RTL,
    AC_LAND: Mode.LAND,
}
# FS_GCS_ENABLE -> the shared state machine's data-link action (0 none, 1 hold, 2 RTL, 3 land)
FS_GCS_ACTION = {0: 0, 1: 2, 2: 2, 3: 2, 4: 3, 5: 3, 6: 2, 7: 1}
NAV_DLL_TO_FS_GCS = {0: 0, 1: 7, 2: 1, 3: 5}

# ArduCopter FENCE_ACTION -> the shared state machine's refusal action (PX4 GF_ACTION codes: 1 warn, 2 hold,
# 3 RTL, 5 land): 0 report only, 1 RTL or land, 2 always land, 3 SmartRTL or RTL, 4 brake or land, 5 SmartRTL or land
FENCE_ACTION_TO_GF = {0: 1, 1: 3, 2: 5, 3: 3, 4: 2, 5: 3}
GF_TO_FENCE_ACTION = {1: 0, 2: 4, 3: 1, 5: 2}
FENCE_TYPE_ALT_MAX = 1

# Where each stack keeps the speeds the emulator flies by: setting -> (parameter, the parameter's unit in SI)
PX4_SETTINGS = (
    ("speed_xy", "MPC_XY_VEL_MAX", 1.0),
    ("speed_up", "MPC_Z_VEL_MAX_UP", 1.0),
    ("speed_down", "MPC_Z_VEL_MAX_DN", 1.0),
    ("accel_xy", "MPC_ACC_HOR_MAX", 1.0),
    ("accel_z", "MPC_ACC_UP_MAX", 1.0),
    ("land_speed", "MPC_LAND_SPEED", 1.0),
)
AC_SETTINGS = (
    ("speed_xy", "WPNAV_SPEED", 0.01),
    ("speed_up", "WPNAV_SPEED_UP", 0.01),
    ("speed_down", "WPNAV_SPEED_DN", 0.01),
    ("accel_xy", "WPNAV_ACCEL", 0.01),
    ("accel_z", "WPNAV_ACCEL_Z", 0.01),
    ("land_speed", "LAND_SPEED", 0.01),
)
CM = 100.0  # ArduCopter's speeds are cm/s, the config's m/s

# ArduCopter's stream groups (REQUEST_DATA_STREAM.req_stream_id -> the messages it sets the rate of), of the
# messages the emulator builds: EXTENDED_STATUS, POSITION, EXTRA1, EXTRA2, EXTRA3; 0 asks for all of them.
# EXTENDED_SYS_STATE (245) and HOME_POSITION (242) are in none: only SET_MESSAGE_INTERVAL or a request.
AC_STREAM_GROUPS = ((2, (1, 24, 87)), (6, (33, 32)), (10, (30,)), (11, (74,)), (12, (147, 2)))
# COMMAND_LONG parameters a NaN in which aborts ArduCopter 4.0's SITL: 5 and 6 of every command (converted to
# int for the log after it ran), and those a command reads (NAV_TAKEOFF's 3 and 7: is_zero, the compare).
AC_NAN_FATAL_ANY = (5, 6)
AC_NAN_FATAL = {22: (3, 7)}
AC_LAND_DISARM_S = 0.4  # LAND: touchdown to "Disarming motors", measured on 4.0.7
AC_PREARM_REPORT_S = 30.0  # AP_Arming_Copter::update(): unprompted PreArm failures this often
MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 2, 3, 4

_ARDUPILOT_ONLY = (
    ParamSpec("FS_GCS_ENABLE", INT32, 0, 7, None, allowed=tuple(FS_GCS_ACTION)),
    ParamSpec("FS_GCS_TIMEOUT", REAL32, 2.0, 120.0, "datalink_loss_timeout"),
    ParamSpec("GUID_TIMEOUT", REAL32, 0.1, 5.0 * 60, "offboard_loss_timeout"),
    ParamSpec("SYSID_MYGCS", INT32, 1, 255, None, default=255.0),
    ParamSpec("FENCE_ENABLE", INT32, 0, 1, None, default=0.0, allowed=(0, 1)),
    ParamSpec("FENCE_TYPE", INT32, 0, 15, None, default=7.0),
    ParamSpec("FENCE_ALT_MAX", REAL32, 10.0, 1000.0, None),  # filled from the resolved ceiling
    ParamSpec("FENCE_RADIUS", REAL32, 30.0, 10000.0, None, default=150.0),  # 4.0.7's SITL: 150 m
    ParamSpec("FENCE_ACTION", INT32, 0, 5, None, allowed=tuple(FENCE_ACTION_TO_GF)),
    # the config's m/s (and m/s^2) in cm/s, within the config's own ranges
    ParamSpec("WPNAV_SPEED", REAL32, 1.0, 100.0 * CM, "max_speed_xy", scale=CM),
    ParamSpec("WPNAV_SPEED_UP", REAL32, 1.0, 50.0 * CM, "max_speed_up", scale=CM),
    ParamSpec("WPNAV_SPEED_DN", REAL32, 1.0, 50.0 * CM, "max_speed_down", scale=CM),
    ParamSpec("WPNAV_ACCEL", REAL32, 1.0, 50.0 * CM, "max_accel_xy", scale=CM),
    ParamSpec("WPNAV_ACCEL_Z", REAL32, 1.0, 50.0 * CM, "max_accel_z", scale=CM),
    ParamSpec("LAND_SPEED", REAL32, 1.0, 20.0 * CM, "land_speed", scale=CM),
    ParamSpec("DISARM_DELAY", INT32, 0, 127, None, default=10.0),  # s armed on the ground; 0 = never
)
# ArduCopter 4's battery monitor and failsafe (AP_BattMonitor_Params).  Its
# default BATT_LOW_VOLT is 10.5 V for a 3S pack, 3.5 V a cell: here 3.5 V times emulator.battery_cells
# unless emulator.battery_low_volt says otherwise; the other defaults are ArduCopter's (0: off, none).
AC_BATTERY_PARAMS = (
    ParamSpec("BATT_CAPACITY", INT32, 0, 1_000_000, "battery_capacity_mah"),
    ParamSpec("BATT_LOW_VOLT", REAL32, 0.0, 100.0, None),
    ParamSpec("BATT_CRT_VOLT", REAL32, 0.0, 100.0, "battery_critical_volt"),
    ParamSpec("BATT_LOW_MAH", REAL32, 0.0, 1_000_000.0, "battery_low_mah"),
    ParamSpec("BATT_CRT_MAH", REAL32, 0.0, 1_000_000.0, "battery_critical_mah"),
    ParamSpec("BATT_FS_LOW_ACT", INT32, 0, 5, "battery_fs_low_action", allowed=(0, 1, 2, 3, 4, 5)),
    ParamSpec("BATT_FS_CRT_ACT", INT32, 0, 5, "battery_fs_critical_action", allowed=(0, 1, 2, 3, 4, 5)),
    ParamSpec("BATT_LOW_TIMER", INT32, 0, 120, "battery_low_timer"),
)
AC_CELL_LOW_VOLT = 3.5  # V a cell: ArduCopter's BATT_LOW_VOLT default (10.5 V) over its 3S
PX4_DEFAULT_EMERGENCY = 0.05  # BAT_EMERGEN_THR's default

# PX4's names that ArduCopter does not have (its own take their place above)
_PX4_ONLY = {
    "COM_OF_LOSS_T",
    "COM_DL_LOSS_T",
    "NAV_DLL_ACT",
    "COM_OBL_RC_ACT",
    "GF_MAX_VER_DIST",
    "GF_ACTION",
    "GF_MAX_HOR_DIST",
    "COM_DISARM_LAND",
    *(name for _, name, _ in PX4_SETTINGS),
    "BAT_LOW_THR",
    "BAT_CRIT_THR",
    "BAT_EMERGEN_THR",
    "COM_LOW_BAT_ACT",
    "BAT1_CAPACITY",
    "BAT1_N_CELLS",
}


@dataclass(frozen=True)
class EmulatedFlavour:
    """How one autopilot stack says things, and the few rules in which stacks differ."""

    name: str
    autopilot: int  # HEARTBEAT.autopilot
    params: tuple[ParamSpec, ...]
    takeoff_long_relative: bool  # COMMAND_LONG NAV_TAKEOFF param 7 above home (else AMSL)
    takeoff_needs_guided: bool
    takeoff_checks_ceiling: bool
    offboard_needs_stream: bool
    position_targets_expire: bool  # a position setpoint stream that stops ends OFFBOARD/GUIDED
    system_time_boot_zero: bool
    bytewise_params: bool = True  # PARAM_VALUE integers bytewise in the float (PX4); ArduPilot casts them
    sw_version: int = (
        (1 << 24) | (15 << 16) | 255
    )  # AUTOPILOT_VERSION.flight_sw_version (PX4 v1.15.0 official)
    settings: tuple[tuple[str, str, float], ...] = PX4_SETTINGS
    # ArduPilot's rules (all off for PX4 and the generic stack)
    stream_groups: tuple[tuple[int, tuple[int, ...]], ...] = ()  # non-empty: streams only what was asked for
    nan_aborts: bool = False  # a NaN where 4.0's SITL traps it: the autopilot process dies
    set_mode_acked: bool = False  # SET_MODE answered by COMMAND_ACK(command = 11)
    refused_mode: int = MAV_RESULT_DENIED  # the result of a mode change the autopilot refuses
    refusal: int = MAV_RESULT_DENIED  # the result of a refused arm, or a take-off refused while disarmed
    waits_for_gps: bool = False  # emulator.prearm_seconds applies: no arming, position nor home before
    auto_disarm: bool = False  # DISARM_DELAY on the ground in any mode; LAND disarms at touchdown
    status_from_land_detector: bool = False  # HEARTBEAT.system_status STANDBY landed, ACTIVE flying
    local_origin_at_home: bool = False  # LOCAL_NED is the EKF origin (home), not the fleet's origin
    failsafe_latches: bool = True  # PX4: the data-link failsafe's mode holds until a GCS is heard again
    reports_time_remaining: bool = True  # BATTERY_STATUS.time_remaining filled (ArduPilot 4.0 sends 0)

    @property
    def param_index(self) -> dict[str, int]:
        return {p.name: i for i, p in enumerate(self.params)}

    @property
    def streams_on_request(self) -> bool:
        return bool(self.stream_groups)

    def setting(self, p: dict[str, float], name: str) -> float:
        """A kinematic setting (``speed_xy``, ``land_speed``, ...) in SI units, from its parameter."""
        for key, param, unit in self.settings:
            if key == name:
                return p[param] * unit
        raise KeyError(name)

    def nan_fatal(self, command: int) -> tuple[int, ...]:
        """The COMMAND_LONG parameters (1-7) a NaN in which kills this autopilot."""
        if not self.nan_aborts:
            return ()
        return AC_NAN_FATAL_ANY + AC_NAN_FATAL.get(command, ())

    # ------------------------------------------------------------ modes on the wire
    def custom_mode(self, mode: Mode) -> int:
        if self.name == "ardupilot":
            return AC_MODES[mode]
        return mode.custom_mode

    def base_mode(self, mode: Mode, armed: bool) -> int:
        if self.name == "ardupilot":  # ArduCopter: custom mode, guided and stabilise enabled
            flags = px4.FLAG_CUSTOM_MODE_ENABLED | px4.FLAG_GUIDED_ENABLED | px4.FLAG_STABILIZE_ENABLED
            return flags | (px4.FLAG_SAFETY_ARMED if armed else 0)
        return mode.base_mode(armed)

    def decode(self, custom_mode: int, sub: int = 0, packed: bool = False) -> Mode | None:
        """The mode a DO_SET_MODE (params 2, 3) or SET_MODE (``packed`` custom_mode) asks for."""
        if self.name == "ardupilot":
            return AC_DECODE.get(int(custom_mode))
        if packed:
            custom_mode, sub = px4.custom_mode_parts(custom_mode)
        return px4.decode_mode(int(custom_mode), int(sub))

    # ------------------------------------------------------------ failsafe parameters
    def datalink_timeout(self, p: dict[str, float]) -> float:
        return p["FS_GCS_TIMEOUT"] if self.name == "ardupilot" else p["COM_DL_LOSS_T"]

    def datalink_action(self, p: dict[str, float]) -> int:
        if self.name == "ardupilot":
            return FS_GCS_ACTION.get(int(p["FS_GCS_ENABLE"]), 2)
        return int(p["NAV_DLL_ACT"])

    def offboard_timeout(self, p: dict[str, float]) -> float:
        return p["GUID_TIMEOUT"] if self.name == "ardupilot" else p["COM_OF_LOSS_T"]

    def ceiling(self, p: dict[str, float]) -> float:
        """The altitude limit above home the vehicle enforces itself (inf: none)."""
        if self.name == "ardupilot":
            on = int(p["FENCE_ENABLE"]) == 1 and int(p["FENCE_TYPE"]) & FENCE_TYPE_ALT_MAX
            return p["FENCE_ALT_MAX"] if on else float("inf")
        return p["GF_MAX_VER_DIST"]

    def max_distance(self, p: dict[str, float]) -> float:
        return 0.0 if self.name == "ardupilot" else p["GF_MAX_HOR_DIST"]

    def fence_action(self, p: dict[str, float]) -> int:
        """What a fence breach does, in PX4's GF_ACTION codes (1 warn, 2 hold, 3 RTL, 5 land)."""
        if self.name == "ardupilot":
            return FENCE_ACTION_TO_GF.get(int(p["FENCE_ACTION"]), 3)
        return int(p["GF_ACTION"])

    def offboard_loss_action(self, p: dict[str, float]) -> int:
        """After the offboard timeout, in PX4's COM_OBL_RC_ACT codes (3 RTL, 4 land, 5 hold)."""
        return int(p.get("COM_OBL_RC_ACT", 5))

    def encode_param(self, kind: int, value: float) -> float:
        return px4.encode_value(kind, value) if self.bytewise_params else float(value)

    def decode_param(self, kind: int, raw: float) -> float:
        return px4.decode_value(kind, raw) if self.bytewise_params else float(raw)

    def counts_gcs_heartbeat(self, p: dict[str, float], sysid: int) -> bool:
        return self.name != "ardupilot" or sysid == int(p["SYSID_MYGCS"])


PX4 = EmulatedFlavour(
    "px4",
    MAV_AUTOPILOT_PX4,
    px4.PARAMS,
    takeoff_long_relative=False,
    takeoff_needs_guided=False,
    takeoff_checks_ceiling=True,
    offboard_needs_stream=True,
    position_targets_expire=True,
    system_time_boot_zero=False,
)
ARDUPILOT = EmulatedFlavour(
    "ardupilot",
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    tuple(p for p in px4.PARAMS if p.name not in _PX4_ONLY) + _ARDUPILOT_ONLY + AC_BATTERY_PARAMS,
    takeoff_long_relative=True,
    takeoff_needs_guided=True,
    takeoff_checks_ceiling=True,
    offboard_needs_stream=False,
    position_targets_expire=False,
    system_time_boot_zero=False,
    bytewise_params=False,
    sw_version=(4 << 24) | (5 << 16) | (7 << 8) | 255,  # ArduCopter V4.5.7
    settings=AC_SETTINGS,
    stream_groups=AC_STREAM_GROUPS,
    nan_aborts=True,
    set_mode_acked=True,
    refused_mode=MAV_RESULT_UNSUPPORTED,
    refusal=MAV_RESULT_FAILED,
    waits_for_gps=True,
    auto_disarm=True,
    status_from_land_detector=True,
    local_origin_at_home=True,
    failsafe_latches=False,
    reports_time_remaining=False,
)
GENERIC = EmulatedFlavour(
    "generic",
    MAV_AUTOPILOT_GENERIC,
    px4.PARAMS,
    takeoff_long_relative=True,
    takeoff_needs_guided=False,
    takeoff_checks_ceiling=False,
    offboard_needs_stream=True,
    position_targets_expire=True,
    system_time_boot_zero=True,
    sw_version=0,
)  # MAVSDK sends 0
FLAVOURS = {f.name: f for f in (PX4, ARDUPILOT, GENERIC)}


def default_value(flavour: EmulatedFlavour, spec: ParamSpec, emu: Any) -> float | None:
    """Values of the flavour's own parameters that do not come straight from an EmulatorConfig field."""
    if spec.name == "FS_GCS_ENABLE":
        return float(NAV_DLL_TO_FS_GCS.get(int(emu.datalink_loss_action), 1))
    if spec.name in ("SYSID_MYGCS", "DISARM_DELAY"):
        return spec.default
    if spec.name == "FS_GCS_TIMEOUT":
        return max(spec.low, float(emu.datalink_loss_timeout))
    if spec.name in ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_RADIUS"):
        return spec.default
    if spec.name == "FENCE_ACTION":
        return float(GF_TO_FENCE_ACTION.get(int(emu.fence_action), 1))
    if spec.name == "BATT_LOW_VOLT":
        volts = emu.battery_low_volt
        return float(AC_CELL_LOW_VOLT * emu.battery_cells if volts is None else volts)
    if spec.name == "BAT_EMERGEN_THR":
        own = emu.battery_emergency
        return float(min(PX4_DEFAULT_EMERGENCY, emu.battery_critical) if own is None else own)
    return None
