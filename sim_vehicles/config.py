"""The emulator's configuration: the shared sections plus ``[emulator]``.

The sections both programs read (region, tree, targets, sensor, mission, simulation, origin) are the
shared core's (:mod:`vehicles.core.config`); ``[emulator]`` is the emulator's alone and lives here,
beside its owner; the ground station's sections (``[gcs]``, tracker, planner) are passed over.  Same
rules as the core's (unknown keys refused, strict types, frozen, validated ranges), so a typo in
``[emulator]`` stops ``sim_vehicles spawn`` before a socket is opened.  The emulator's knobs that
have a PX4 parameter carry that parameter's name in their description; the emulator exposes them
under those names over the MAVLink parameter protocol, with these values as defaults.  All times
are simulated seconds (``--speedup`` compresses them on the wall clock).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from vehicles.core.config import ConfigSection, SharedConfig, load_sections


class EmulatorConfig(ConfigSection):
    """The emulated PX4 multirotors of ``sim_vehicles spawn`` (rates in simulated Hz)."""

    world_hz: float = Field(20.0, ge=1.0, le=200.0, description="world tick: kinematics, failsafes, targets")
    heartbeat_hz: float = Field(1.0, gt=0.0, le=50.0)
    telemetry_hz: float = Field(
        10.0, gt=0.0, le=100.0, description="GPS_RAW_INT, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE"
    )
    status_hz: float = Field(
        1.0,
        gt=0.0,
        le=50.0,
        description="SYS_STATUS, BATTERY_STATUS, EXTENDED_SYS_STATE, VFR_HUD, SYSTEM_TIME",
    )
    home_hz: float = Field(0.5, gt=0.0, le=10.0, description="HOME_POSITION")
    detection_hz: float = Field(
        1.0, gt=0.0, le=50.0, description="camera frames (TARGET_RELATIVE) per second"
    )

    max_speed_xy: float = Field(
        12.0, gt=0.0, le=100.0, description="MPC_XY_VEL_MAX (m/s); ardupilot WPNAV_SPEED (cm/s)"
    )
    max_speed_up: float = Field(
        3.0, gt=0.0, le=50.0, description="MPC_Z_VEL_MAX_UP (m/s); ardupilot WPNAV_SPEED_UP (cm/s)"
    )
    max_speed_down: float = Field(
        1.5, gt=0.0, le=50.0, description="MPC_Z_VEL_MAX_DN (m/s); ardupilot WPNAV_SPEED_DN (cm/s)"
    )
    max_accel_xy: float = Field(
        5.0, gt=0.0, le=50.0, description="MPC_ACC_HOR_MAX (m/s^2); ardupilot WPNAV_ACCEL (cm/s^2)"
    )
    max_accel_z: float = Field(
        4.0, gt=0.0, le=50.0, description="MPC_ACC_UP_MAX (m/s^2); ardupilot WPNAV_ACCEL_Z (cm/s^2)"
    )
    max_yaw_rate_deg: float = Field(45.0, gt=0.0, le=720.0, description="MPC_YAWRAUTO_MAX (deg/s)")
    land_speed: float = Field(
        0.7, gt=0.0, le=20.0, description="MPC_LAND_SPEED (m/s); ardupilot LAND_SPEED (cm/s)"
    )
    takeoff_altitude: float = Field(2.5, gt=0.0, le=10_000.0, description="MIS_TAKEOFF_ALT (m above home)")
    rtl_return_altitude: float = Field(60.0, ge=0.0, le=10_000.0, description="RTL_RETURN_ALT (m above home)")
    disarm_after_land: float = Field(
        2.0,
        ge=0.0,
        le=600.0,
        description="COM_DISARM_LAND (s); ardupilot disarms at touchdown, or after DISARM_DELAY",
    )
    prearm_seconds: float = Field(
        0.0,
        ge=0.0,
        le=3600.0,
        description="ardupilot: s after boot until the EKF uses the GPS (no arming before; its origin and "
        "home at a third of it); 0 = ready at once",
    )

    fence_margin: float = Field(
        50.0, ge=0.0, description="setpoints further than this outside the region are refused (m)"
    )
    fence_max_distance: float = Field(
        0.0, ge=0.0, description="GF_MAX_HOR_DIST: max horizontal distance from home (m), 0 = off"
    )
    ceiling: float | None = Field(
        None, gt=0.0, description="GF_MAX_VER_DIST (m above home); None = 1.25 x the quad-tree root altitude"
    )
    fence_action: Literal[1, 2, 3, 5] = Field(
        2,
        description="GF_ACTION: 1 = warn and refuse, 2 = refuse and HOLD, 3 = refuse and RTL, 5 = refuse and LAND",
    )

    offboard_loss_timeout: float = Field(1.0, gt=0.0, le=600.0, description="COM_OF_LOSS_T (s)")
    offboard_loss_action: Literal[3, 4, 5] = Field(
        5, description="COM_OBL_RC_ACT: what follows COM_OF_LOSS_T: 3 RTL, 4 LAND, 5 HOLD"
    )
    datalink_loss_timeout: int = Field(10, ge=1, le=3600, description="COM_DL_LOSS_T (s)")
    datalink_loss_action: Literal[0, 1, 2, 3] = Field(
        2, description="NAV_DLL_ACT: 0 off, 1 HOLD, 2 RTL (then land), 3 LAND"
    )

    # The battery (sim_vehicles.battery).  Without battery_minutes it is the flat one: battery_flight_time of
    # armed time empties it at one rate, and PX4 returns below BAT_LOW_THR and lands below BAT_CRIT_THR.  With
    # battery_minutes it is realistic, and PX4's own failsafe applies (COM_LOW_BAT_ACT); ArduCopter's own
    # applies with either (sim_vehicles.battery_failsafe).
    battery_minutes: float | None = Field(
        None,
        gt=0.0,
        le=1000.0,
        description="hover endurance from full, simulated minutes (spawn --battery-minutes): the realistic "
        "battery (draw by flight phase, LiPo voltage, PX4's own failsafe, a fall when empty); "
        "None = the flat battery of battery_flight_time",
    )
    battery_flight_time: float = Field(
        1800.0, gt=0.0, description="flat battery: seconds of armed time on a full battery"
    )
    battery_initial: float = Field(1.0, gt=0.0, le=1.0, description="state of charge at boot (0-1]")
    battery_capacity_mah: float = Field(
        5000.0,
        gt=0.0,
        le=1_000_000.0,
        description="pack capacity, mAh: PX4 BAT1_CAPACITY, ardupilot BATT_CAPACITY",
    )
    battery_cells: int = Field(
        4, ge=1, le=14, description="LiPo cells in series (4.20 V full, 3.30 V empty each): PX4 BAT1_N_CELLS"
    )
    battery_climb_factor: float = Field(
        1.35, ge=1.0, le=5.0, description="realistic battery: current while climbing, times the hover current"
    )
    battery_cruise_factor: float = Field(
        1.1,
        ge=0.5,
        le=5.0,
        description="realistic battery: current while flying across (above 1 m/s), times the hover current",
    )
    battery_idle_amps: float = Field(
        0.5, ge=0.0, le=50.0, description="realistic battery: current disarmed (avionics), A"
    )
    battery_hover_sag: float = Field(
        0.06,
        ge=0.0,
        le=1.0,
        description="voltage sag under load, V a cell at the hover current (in proportion to the current)",
    )
    battery_swap_seconds: float = Field(
        0.0,
        ge=0.0,
        description="a ground crew fits a full pack to a vehicle landed and disarmed this long, simulated s "
        "(spawn --battery-swap-seconds); 0 = never",
    )
    battery_low: float = Field(
        0.15, ge=0.0, lt=1.0, description="BAT_LOW_THR: below it, RTL (flat); PX4's low warning (realistic)"
    )
    battery_critical: float = Field(
        0.07,
        ge=0.0,
        lt=1.0,
        description="BAT_CRIT_THR: below it, LAND (flat); PX4's critical level (realistic, COM_LOW_BAT_ACT)",
    )
    battery_emergency: float | None = Field(
        None, ge=0.0, lt=1.0, description="BAT_EMERGEN_THR; None = 0.05, or BAT_CRIT_THR if lower"
    )
    battery_low_action: Literal[0, 2, 3] = Field(
        0,
        description="COM_LOW_BAT_ACT (realistic battery): 0 warn, 2 land at critical, 3 RTL at critical and land "
        "at emergency",
    )
    battery_low_volt: float | None = Field(
        None,
        ge=0.0,
        le=100.0,
        description="ardupilot BATT_LOW_VOLT, V; None = 3.5 V a cell (ArduCopter's 10.5 V on 3S)",
    )
    battery_critical_volt: float = Field(
        0.0, ge=0.0, le=100.0, description="ardupilot BATT_CRT_VOLT, V; 0 off"
    )
    battery_low_mah: float = Field(0.0, ge=0.0, description="ardupilot BATT_LOW_MAH: remaining mAh; 0 off")
    battery_critical_mah: float = Field(
        0.0, ge=0.0, description="ardupilot BATT_CRT_MAH: remaining mAh; 0 off"
    )
    battery_fs_low_action: Literal[0, 1, 2, 3, 4, 5] = Field(
        0,
        description="ardupilot BATT_FS_LOW_ACT: 0 none, 1 land, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or "
        "land, 5 terminate",
    )
    battery_fs_critical_action: Literal[0, 1, 2, 3, 4, 5] = Field(
        0, description="ardupilot BATT_FS_CRT_ACT, as battery_fs_low_action"
    )
    battery_low_timer: int = Field(
        10, ge=0, le=120, description="ardupilot BATT_LOW_TIMER: s a low voltage must last; 0 = at once"
    )

    spawn_x: float | None = Field(
        None, description="east of the origin of the first vehicle (m); None = centre"
    )
    spawn_y: float | None = Field(
        None, description="north of the origin of the first vehicle (m); None = centre"
    )
    spawn_spacing: float = Field(
        5.0, ge=0.0, le=1000.0, description="vehicles stand in a row, this far apart (m)"
    )
    spawn_row: int | None = Field(
        None, ge=1, description="vehicles per row (rows spawn_spacing apart northwards); None = one row"
    )

    @model_validator(mode="after")
    def _battery_order(self) -> EmulatorConfig:
        if self.battery_critical > self.battery_low:
            raise ValueError(
                f"battery_critical = {self.battery_critical} must not exceed battery_low = {self.battery_low}"
            )
        return self


class EmulatorFileConfig(SharedConfig):
    """The emulator's view of a mission file: the shared sections and ``[emulator]``."""

    emulator: EmulatorConfig = EmulatorConfig()


def load_emulator_config(
    path: Path | str | None = None,
    overrides: dict[str, Any] | None = None,
    flags: dict[str, str] | None = None,
) -> EmulatorFileConfig:
    """What ``sim_vehicles spawn`` loads: ``path``, or the embedded live default the GCS falls back to too."""
    return load_sections(EmulatorFileConfig, path, overrides, flags)
