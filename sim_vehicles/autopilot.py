"""One emulated PX4 multirotor's brain: modes, arming, setpoints, fence and failsafes.

Why apart from the link: everything here is decided on simulated time handed in by the caller
(``tick(now, dt)``, ``setpoint(..., now)``), with no sockets and no clock of its own, so the rules
a ground station depends on -- OFFBOARD only while setpoints stream, HOLD when they stop, the
NAV_DLL_ACT action when the GCS heartbeat stops, the low-battery failsafe, refusal of setpoints outside
the fence -- are plain method calls that a test can drive step by step.  The MAVLink layer
(:mod:`sim_vehicles.vehicle`) translates messages into these calls and the results back.

The few rules in which autopilot stacks differ (GUIDED before take-off, which setpoints time out,
which failsafe parameters, ArduPilot's wait for the GPS and its auto-disarm) are asked of ``flavour``
(:mod:`sim_vehicles.flavours`; PX4 by default).

Positions are local ENU (m) around the fleet's origin; home is where the vehicle booted.
Events a ground station should hear about are queued in ``events`` as (severity, text) for
STATUSTEXT.

The battery (:mod:`sim_vehicles.battery`) drains by flight phase each tick; its failsafe is the flavour's
(:mod:`sim_vehicles.battery_failsafe`); what the vehicle reports of it goes through its gauge
(:mod:`sim_vehicles.battery_gauge`).  A realistic battery that empties in the air stops the motors: the
vehicle falls, and is wrecked.  A ground crew fits a full pack to a vehicle that has stood landed and
disarmed for ``battery_swap_s`` (0: never).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_vehicles import battery_failsafe as bfs
from sim_vehicles.battery import Battery, Pack, phase_of
from sim_vehicles.battery_gauge import Gauge
from sim_vehicles.flavours import AC_LAND_DISARM_S, AC_PREARM_REPORT_S, PX4, EmulatedFlavour, default_value
from sim_vehicles.kinematics import Goal, KinState, Limits, step
from sim_vehicles.px4 import Mode
from vehicles.protocols.fence import Polygon

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO = 0, 1, 2, 3, 4, 5, 6
# MAV_LANDED_STATE
ON_GROUND, IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4

GROUND_Z = 0.05  # below this altitude (m) and not climbing, the vehicle stands on the ground
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2 that overrides checks
LAND_SLOW_ALT = 10.0  # m: below it a landing slows to MPC_LAND_SPEED (PX4's MPC_LAND_ALT1 default)


@dataclass(frozen=True)
class Fence:
    """Where setpoints may lead: the region grown by ``margin``, a radius around home, a ceiling."""

    x0: float
    y0: float
    x1: float
    y1: float
    ceiling: float  # m above home
    max_distance: float = 0.0  # from home, 0 = off
    # Inclusion polygons uploaded by a ground station (FENCE mission), as (north, east) vertices in the
    # local frame; when any is set they replace the configured rectangle, as on PX4 and ArduPilot.
    polygons: tuple[Polygon, ...] = ()

    def violation(self, pos: np.ndarray, home: np.ndarray) -> str | None:
        """Why ``pos`` is outside the fence, or None when it is inside."""
        x, y, z = (float(v) for v in pos)
        if self.polygons:
            if not any(p.contains(y, x) for p in self.polygons):
                return f"({x:.0f},{y:.0f}) outside fence"
        elif not (self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1):
            return f"({x:.0f},{y:.0f}) outside fence"
        if z > self.ceiling:
            return f"alt {z:.0f}m above ceiling {self.ceiling:.0f}m"
        if self.max_distance > 0.0 and math.hypot(x - home[0], y - home[1]) > self.max_distance:
            return f"more than {self.max_distance:.0f}m from home"
        return None


@dataclass
class Setpoint:
    """The latest accepted SET_POSITION_TARGET_*: what to track, when it came, how to echo it."""

    goal: Goal
    received: float  # simulated time
    kind: str  # "local" or "global"
    echo: dict[str, Any]  # fields of the POSITION_TARGET_* echo


@dataclass
class Autopilot:
    sysid: int
    home: np.ndarray  # (3,) ENU
    params: dict[str, float]
    fence: Fence
    battery_flight_time: float  # the flat battery's, when ``battery`` is not given
    soc: float = 1.0  # the true state of charge, 0..1 (the battery's remaining, kept in step with it)
    flavour: EmulatedFlavour = PX4
    battery: Battery = None  # type: ignore[assignment]  # None: a flat battery of battery_flight_time at soc
    gauge: Gauge = field(default_factory=Gauge)
    battery_swap_s: float = 0.0  # a ground crew's swap after this long landed and disarmed; 0 = never
    state: KinState = field(init=False)
    mode: Mode = Mode.HOLD
    armed: bool = False
    events: list[tuple[int, str]] = field(default_factory=list)
    setpoint: Setpoint | None = None
    hold_at: np.ndarray | None = None
    takeoff_z: float = 0.0
    rtl_phase: str = ""  # climb, return, descend
    landed_since: float | None = None
    last_gcs_heartbeat: float | None = None
    datalink_lost: bool = False
    bms: bfs.BatteryWatch = field(default_factory=bfs.BatteryWatch)  # the low-battery failsafe's state
    disarmed_at: float | None = None  # when it last disarmed (the ground crew's clock)
    wrecked: bool = False  # fell out of the sky: it never arms again
    fence_polygons: tuple[Polygon, ...] = ()  # uploaded FENCE, local (north, east) vertices
    prearm_seconds: float = 0.0  # ArduPilot: until then the EKF does not use the GPS (origin at a third)
    now: float = 0.0  # the simulated time of the last tick
    prearm_reports: int = 0  # unprompted PreArm reports so far
    gps_said: int = 0  # 1 once the EKF origin was announced, 2 once "using GPS" was

    def __post_init__(self) -> None:
        self.state = KinState.at(*self.home)
        if self.battery is None:
            self.battery = Battery.charged(Pack(hover_s=self.battery_flight_time, flat=True), self.soc)
        self.soc = self.battery.remaining
        if not self.flavour.waits_for_gps:
            self.prearm_seconds = 0.0

    # ------------------------------------------------------------------ derived state
    @property
    def pos(self) -> np.ndarray:
        return self.state.pos

    @property
    def in_air(self) -> bool:
        return self.state.pos[2] > GROUND_Z or self.state.vel[2] > 0.05

    @property
    def landed_state(self) -> int:
        if not self.in_air:
            return ON_GROUND
        if self.mode is Mode.TAKEOFF:
            return LANDED_TAKEOFF
        if self.mode is Mode.LAND or (self.mode is Mode.RTL and self.rtl_phase == "descend"):
            return LANDED_LANDING
        return IN_AIR

    @property
    def in_failsafe(self) -> bool:
        """A failsafe condition holds (HEARTBEAT reports MAV_STATE_CRITICAL: PX4 while armed, ArduPilot always)."""
        return self.datalink_lost or self.bms.level > bfs.NONE

    @property
    def origin_set(self) -> bool:
        """The EKF has an origin, and the vehicle a home: positions and HOME_POSITION can be reported."""
        return self.now >= self.prearm_seconds / 3.0

    @property
    def gps_ready(self) -> bool:
        """The EKF uses the GPS (ArduPilot arms in GUIDED only then); always, for the other flavours."""
        return self.now >= self.prearm_seconds

    @property
    def prearm_ok(self) -> bool:
        return self.gps_ready and not self.wrecked and self.battery_refusal() is None

    @property
    def battery_rules(self) -> str:
        """Whose low-battery failsafe applies: ArduCopter's own; PX4's own with the realistic battery, else the
        flat battery's simple rule (:mod:`sim_vehicles.battery_failsafe`)."""
        if self.flavour.name == "ardupilot":
            return "ardupilot"
        return "flat" if self.battery.pack.flat else "px4"

    def battery_refusal(self) -> str | None:
        """Why the battery forbids arming, as the flavour says it; None if it does not."""
        return bfs.prearm_refusal(self.battery_rules, self.params, self.battery, self.bms)

    def limits(self) -> Limits:
        p, f = self.params, self.flavour
        return Limits(
            speed_xy=f.setting(p, "speed_xy"),
            speed_up=f.setting(p, "speed_up"),
            speed_down=f.setting(p, "speed_down"),
            accel_xy=f.setting(p, "accel_xy"),
            accel_z=f.setting(p, "accel_z"),
            yaw_rate=math.radians(p["MPC_YAWRAUTO_MAX"]),
        )

    def current_fence(self) -> Fence:
        return Fence(
            self.fence.x0,
            self.fence.y0,
            self.fence.x1,
            self.fence.y1,
            ceiling=self.flavour.ceiling(self.params),
            max_distance=self.flavour.max_distance(self.params),
            polygons=self.fence_polygons,
        )

    def say(self, severity: int, text: str) -> None:
        self.events.append((severity, text[:50]))

    # ------------------------------------------------------------------ mode changes
    def _enter(self, mode: Mode, why: str = "") -> None:
        if mode is Mode.HOLD:
            self.hold_at = self.state.pos.copy()
        if mode is Mode.RTL:
            self.rtl_phase = "climb"
        if mode is not self.mode and why:
            self.say(WARNING if why.startswith("Failsafe") else INFO, why)
        self.mode = mode

    @property
    def failsafe_latched(self) -> Mode | None:
        """The mode a data-link-loss failsafe holds the vehicle in while the GCS stays silent, if any.

        As PX4's failsafe state machine: while the condition lasts, its action keeps the vehicle; a
        MAVLink mode change (from whoever is still talking without a heartbeat) is denied, so the
        configured landing cannot be undone until a GCS is heard again.  ArduCopter has no such latch:
        its GCS failsafe switches the mode once, and any mode change after that is taken.
        """
        if not (self.flavour.failsafe_latches and self.datalink_lost and self.armed and self.in_air):
            return None
        return {1: Mode.HOLD, 2: Mode.RTL, 3: Mode.LAND}.get(int(self.params["NAV_DLL_ACT"]))

    def set_mode(self, mode: Mode, now: float) -> int:
        """DO_SET_MODE / SET_MODE: PX4's rules for which switches are allowed."""
        latched = self.failsafe_latched
        if latched is not None and mode is not latched:
            self.say(WARNING, f"Failsafe {latched.name}: mode change denied")
            return DENIED
        if mode is Mode.OFFBOARD and not self.setpoint_streaming(now):
            if self.flavour.offboard_needs_stream:
                self.say(WARNING, "Switching to Offboard denied: no setpoint stream")
                return DENIED
            self.setpoint = None  # ArduCopter GUIDED: entered first, holds until a target comes
            self.hold_at = self.state.pos.copy()
        if mode is Mode.TAKEOFF:
            return self.takeoff(None, now)
        if mode is Mode.RTL:
            return self.return_to_launch()
        if mode is Mode.LAND:
            return self.land()
        self._enter(mode)
        return ACCEPTED

    def arm(self, force: bool = False) -> int:
        refused = self.flavour.refusal
        if self.armed:
            return ACCEPTED
        if not self.gps_ready:  # ArduCopter: GUIDED needs a position, forced or not
            self.say(CRITICAL, "PreArm: Need 3D Fix")
            return refused
        if self.wrecked:
            self.say(CRITICAL, "Arming denied: vehicle crashed")
            return refused
        battery = self.battery_refusal()
        if not force and battery is not None:
            self.say(CRITICAL, battery)
            return refused
        if not force and self.in_air:
            self.say(CRITICAL, "Arming denied: vehicle in air")
            return refused
        self.armed = True
        self.landed_since = None
        self.disarmed_at = None
        self.say(INFO, "Armed by external command")
        return ACCEPTED

    def disarm(self, force: bool = False) -> int:
        if not self.armed:
            return ACCEPTED
        if self.in_air and not force:
            self.say(CRITICAL, "Disarming denied: vehicle in air")
            return DENIED
        self._disarm("Disarmed by external command")
        return ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.disarmed_at = self.now
        # its motors stop: it falls (a forced disarm in flight) or settles (standing under GROUND_Z)
        if self.state.pos[2] > 0.0:
            self.state = KinState.at(self.state.pos[0], self.state.pos[1], 0.0, self.state.yaw)
        self.say(INFO, why)

    def _fall(self, why: str) -> None:
        """The motors stop in the air: it drops to the ground, disarmed, and is wrecked."""
        self.say(ERROR, why)
        self.wrecked = True
        self._disarm("Disarmed: motors stopped in flight")

    def takeoff(self, altitude: float | None, now: float) -> int:
        """Climb straight up to ``altitude`` m above home (None: MIS_TAKEOFF_ALT), then HOLD."""
        if not self.armed:
            self.say(CRITICAL, "Takeoff denied: disarmed")
            return self.flavour.refusal
        if self.flavour.takeoff_needs_guided and self.mode is not Mode.OFFBOARD:
            self.say(CRITICAL, "Takeoff denied: not in GUIDED")
            return DENIED
        z = self.params["MIS_TAKEOFF_ALT"] if altitude is None or not math.isfinite(altitude) else altitude
        if z <= 0:
            self.say(CRITICAL, f"Takeoff denied: altitude {z:.1f}m")
            return DENIED
        if self.flavour.takeoff_checks_ceiling and z > self.flavour.ceiling(self.params):
            self.say(CRITICAL, f"Takeoff denied: {z:.0f}m above ceiling")
            return DENIED
        self.takeoff_z = z
        self.hold_at = np.array([self.state.pos[0], self.state.pos[1], z])
        self._enter(Mode.TAKEOFF, f"Takeoff to {z:.1f} m")
        return ACCEPTED

    def land(self) -> int:
        self._enter(Mode.LAND, "Landing at current position")
        return ACCEPTED

    def return_to_launch(self) -> int:
        self._enter(Mode.RTL, "Returning to launch")
        return ACCEPTED

    # ------------------------------------------------------------------ inputs
    def gcs_heartbeat(self, now: float, sysid: int = 255) -> None:
        if not self.flavour.counts_gcs_heartbeat(self.params, sysid):
            return  # ArduPilot: only SYSID_MYGCS keeps the GCS failsafe away
        self.last_gcs_heartbeat = now
        if self.datalink_lost:
            self.datalink_lost = False
            self.say(INFO, "Data link regained")

    def setpoint_streaming(self, now: float) -> bool:
        return self.setpoint is not None and now - self.setpoint.received <= self.flavour.offboard_timeout(
            self.params
        )

    def offer_setpoint(self, sp: Setpoint, target: np.ndarray | None) -> bool:
        """A SET_POSITION_TARGET_* arrived; ``target`` is its position goal (ENU) if it has one.

        A setpoint outside the fence or above the ceiling is refused with a STATUSTEXT, and the
        vehicle holds where it is (GF_ACTION 2: HOLD mode; 1: stay in OFFBOARD at this position).
        """
        if target is not None:
            why = self.current_fence().violation(target, self.home)
            if why is not None:
                self._fence_refusal(f"Geofence: setpoint {why}", sp.received)
                return False
        self.setpoint = sp
        return True

    def _fence_refusal(self, text: str, now: float) -> None:
        self.say(CRITICAL, text)
        here = self.state.pos.copy()
        action = self.flavour.fence_action(self.params)
        if self.mode is Mode.OFFBOARD and action == 2:
            self._enter(Mode.HOLD)
        elif self.mode is Mode.OFFBOARD and action == 3:
            self._enter(Mode.RTL, "Geofence breached: RTL")
        elif self.mode is Mode.OFFBOARD and action == 5:
            self._enter(Mode.LAND, "Geofence breached: landing")
        elif self.mode is Mode.OFFBOARD:  # GF_ACTION 1: keep the stream alive but hold here until a valid one
            self.setpoint = Setpoint(Goal(pos_xy=here[:2], pos_z=float(here[2])), now, "local", {})
            self.hold_at = here
        # In any other mode a refused setpoint changes nothing: it does not count as a stream either, so a
        # client that only sends points outside the fence can never switch the vehicle to OFFBOARD.

    # ------------------------------------------------------------------ time
    def tick(self, now: float, dt: float) -> None:
        """Advance ``dt`` simulated seconds ending at ``now``: failsafes, then motion, then battery."""
        self.now = now
        self._readiness(now)
        self._failsafes(now)
        if self.armed:
            goal = self._goal(now)
            before = self.state.pos.copy()
            self.state = step(self.state, goal, self.limits(), dt)
            if self.mode is Mode.OFFBOARD and self.setpoint is not None and self.setpoint.goal.pos_xy is None:
                why = self.current_fence().violation(self.state.pos, self.home)  # velocity control
                if why is not None and self.current_fence().violation(before, self.home) is None:
                    self.state = KinState(before, np.zeros(3), self.state.yaw, np.zeros(3))
                    self._fence_refusal(f"Geofence: {why}", now)
            self._progress(now)
        elif self.in_air:  # disarmed in flight cannot happen except by force, which drops it
            self.state = KinState.at(self.state.pos[0], self.state.pos[1], 0.0, self.state.yaw)
        self._battery(now, dt)

    def _battery(self, now: float, dt: float) -> None:
        """The pack drains by this tick's phase; empty in the air it stops the motors; the ground crew swaps it."""
        battery = self.battery
        battery.step(dt, phase_of(self.armed, self.in_air, self.state.vel))
        self.soc = battery.remaining
        self.gauge.observe(battery, self.in_air)
        if battery.empty and self.armed and self.in_air and not battery.pack.flat:
            self._fall("Battery empty: motors stopped, falling")
        crew = self.battery_swap_s
        if (
            crew > 0.0
            and not self.armed
            and not self.in_air
            and not self.wrecked
            and self.disarmed_at is not None
            and now - self.disarmed_at >= crew - 1e-9
        ):
            self.disarmed_at = None
            if battery.consumed_mah > 0.0:
                battery.swap()
                self.soc = battery.remaining
                self.bms.reset()
                self.say(INFO, "Battery swapped: full pack fitted")

    def _goal(self, now: float) -> Goal:
        p = self.params
        pos = self.state.pos
        if self.mode is Mode.OFFBOARD and self.setpoint is not None:
            return self.setpoint.goal
        if self.mode is Mode.TAKEOFF:
            return Goal(pos_xy=self.hold_at[:2], pos_z=self.takeoff_z)
        if self.mode is Mode.LAND:
            return Goal(vel_z=-self._descent_speed())
        if self.mode is Mode.RTL:
            z_rtl = max(float(pos[2]), p["RTL_RETURN_ALT"])
            if self.rtl_phase == "climb":
                return Goal(pos_z=z_rtl)
            if self.rtl_phase == "return":
                return Goal(pos_xy=self.home[:2], pos_z=float(pos[2]))
            return Goal(pos_xy=self.home[:2], vel_z=-self._descent_speed())
        if self.hold_at is None:
            self.hold_at = pos.copy()
        return Goal(pos_xy=self.hold_at[:2], pos_z=float(self.hold_at[2]) if self.in_air else float(pos[2]))

    def _descent_speed(self) -> float:
        """Descend at MPC_Z_VEL_MAX_DN (WPNAV_SPEED_DN), slowing to MPC_LAND_SPEED (LAND_SPEED) below
        LAND_SLOW_ALT."""
        p, f = self.params, self.flavour
        land = f.setting(p, "land_speed")
        return land if self.state.pos[2] < LAND_SLOW_ALT else max(f.setting(p, "speed_down"), land)

    def _readiness(self, now: float) -> None:
        """ArduPilot's EKF: the origin (and home) at a third of ``prearm_seconds``, the GPS used at its end,
        and until then the PreArm failure repeated every AC_PREARM_REPORT_S while disarmed (AP_Arming)."""
        if not self.flavour.waits_for_gps:
            return
        if self.gps_said < 1 and self.origin_set:
            self.gps_said = 1
            self.say(INFO, "EKF3 IMU0 origin set")
        if self.gps_said < 2 and self.gps_ready:
            self.gps_said = 2
            self.say(INFO, "EKF3 IMU0 is using GPS")
        elif not self.gps_ready and not self.armed and now >= AC_PREARM_REPORT_S * (self.prearm_reports + 1):
            self.prearm_reports += 1
            self.say(CRITICAL, "PreArm: Need 3D Fix")

    def _progress(self, now: float) -> None:
        """Mode transitions that come from reaching something: takeoff height, home, the ground."""
        pos = self.state.pos
        if self.mode is Mode.TAKEOFF and abs(pos[2] - self.takeoff_z) < 0.2 and abs(self.state.vel[2]) < 0.3:
            if self.flavour.takeoff_needs_guided:  # ArduCopter stays in GUIDED, holding where it got to
                self.setpoint = None
                self.hold_at = pos.copy()
                self._enter(Mode.OFFBOARD)
            else:
                self._enter(Mode.HOLD)
        elif self.mode is Mode.RTL:
            if self.rtl_phase == "climb" and pos[2] >= self.params["RTL_RETURN_ALT"] - 0.5:
                self.rtl_phase = "return"
            elif self.rtl_phase == "return" and np.hypot(*(pos[:2] - self.home[:2])) < 1.0:
                self.rtl_phase = "descend"
                self.say(INFO, "RTL: landing at home")
        if self.flavour.auto_disarm:
            self._auto_disarm(now)
        elif self.armed and not self.in_air and self.mode in (Mode.LAND, Mode.RTL, Mode.HOLD):
            if self.landed_since is None:
                self.landed_since = now
                if self.mode in (Mode.LAND, Mode.RTL):
                    self.say(INFO, "Landing detected")
            elif now - self.landed_since >= self.params["COM_DISARM_LAND"] and self.mode is not Mode.HOLD:
                self._disarm("Disarmed after landing")
                self._enter(Mode.HOLD)
        else:
            self.landed_since = None

    def _auto_disarm(self, now: float) -> None:
        """ArduCopter: LAND (and RTL's landing) disarm at touchdown; on the ground in any other mode, after
        DISARM_DELAY (0: never) -- a vehicle armed and not taken off disarms itself.  The mode stays."""
        if not self.armed or self.in_air:
            self.landed_since = None
            return
        if self.landed_since is None:
            self.landed_since = now
            return
        landing = self.mode in (Mode.LAND, Mode.RTL)
        delay = AC_LAND_DISARM_S if landing else float(self.params["DISARM_DELAY"])
        if (landing or delay > 0) and now - self.landed_since >= delay - 1e-9:
            self._disarm("Disarming motors")

    def _failsafes(self, now: float) -> None:
        p = self.params
        if self.mode is Mode.OFFBOARD and self.setpoint is not None and not self.setpoint_streaming(now):
            if self.flavour.position_targets_expire:
                action = self.flavour.offboard_loss_action(p)
                if action == 3:
                    self._enter(Mode.RTL, "Failsafe: offboard lost, RTL")
                elif action == 4:
                    self._enter(Mode.LAND, "Failsafe: offboard lost, landing")
                else:
                    self._enter(Mode.HOLD, "Failsafe: offboard lost, holding")
            elif self.setpoint.goal.pos_xy is None or self.setpoint.goal.pos_z is None:
                # ArduCopter GUID_TIMEOUT: a velocity target that is not renewed stops; it stays GUIDED
                self.setpoint = None
                self.hold_at = self.state.pos.copy()
                self.say(WARNING, "GUIDED: velocity target timed out, stopping")
        if (
            self.last_gcs_heartbeat is not None
            and not self.datalink_lost
            and now - self.last_gcs_heartbeat > self.flavour.datalink_timeout(p)
        ):
            self.datalink_lost = True
            action = self.flavour.datalink_action(p)
            if action == 0 or not (self.armed and self.in_air):
                self.say(WARNING, "Data link lost")
            elif action == 1:
                self._enter(Mode.HOLD, "Failsafe: data link lost, holding")
            elif action == 2:
                self._enter(Mode.RTL, "Failsafe: data link lost, RTL")
            elif action == 3:
                self._enter(Mode.LAND, "Failsafe: data link lost, landing")
        if self.armed:
            verdict = bfs.check(
                self.battery_rules, p, self.battery, self.bms, now, self.in_air, self.mode is Mode.LAND
            )
            if verdict is not None:
                self._battery_failsafe(verdict)

    def _battery_failsafe(self, verdict: bfs.Verdict) -> None:
        for severity, text in verdict.texts:
            self.say(severity, text)
        if verdict.action == bfs.DISARM:
            if self.in_air:
                self._fall("Battery failsafe: terminate, motors stopped")
            else:
                self._disarm("Battery failsafe: disarming")
        elif verdict.action == bfs.LAND and self.mode is not Mode.LAND:
            self._enter(Mode.LAND, verdict.why)
        elif verdict.action == bfs.RTL and self.mode is not Mode.RTL:
            self._enter(Mode.RTL, verdict.why)


def default_params(emu: Any, ceiling: float, sysid: int, flavour: EmulatedFlavour = PX4) -> dict[str, float]:
    """Initial parameter values from an :class:`sim_vehicles.config.EmulatorConfig`."""
    values: dict[str, float] = {}
    for spec in flavour.params:
        own = default_value(flavour, spec, emu)
        if own is not None:
            values[spec.name] = own
        elif spec.name in ("GF_MAX_VER_DIST", "FENCE_ALT_MAX"):
            values[spec.name] = ceiling
        elif spec.name == "MAV_SYS_ID":
            values[spec.name] = float(sysid)
        else:
            values[spec.name] = float(getattr(emu, spec.field)) * spec.scale
    return values
