"""The autopilots' own low-battery failsafes: when each warns, what it says, and what it does.

Why apart from the autopilot: the stacks disagree on almost everything here -- PX4 watches the remaining
fraction and acts only at *critical* (COM_LOW_BAT_ACT), ArduCopter watches the voltage (for BATT_LOW_TIMER
seconds) and the remaining mAh and acts at *low* already (BATT_FS_LOW_ACT) -- and a ground station that
plans returns must meet each one as it is.  Pure decisions on the true battery and the parameters: a
:class:`Verdict` (what to say, what to do) for the autopilot to carry out.  Checked while armed, as both
stacks do; the level only rises, until a new pack is fitted (:meth:`BatteryWatch.reset`).

* ``flat`` -- PX4's and the generic stack's with the flat battery, a simple rule: RTL below BAT_LOW_THR,
  LAND below BAT_CRIT_THR, in the air only, whatever COM_LOW_BAT_ACT says.
* ``px4`` (v1.14+, with the realistic battery) -- levels LOW < BAT_LOW_THR, CRITICAL < BAT_CRIT_THR,
  EMERGENCY < BAT_EMERGEN_THR of the remaining fraction, each announced ("Low battery level!" ...);
  COM_LOW_BAT_ACT 0 only warns, 2 lands at critical, 3 returns at critical and lands at emergency; the
  action is taken in the air.  PX4 has no action at *low*.  Its 5 s COM_FAIL_ACT_T hold before the action
  is not emulated: the action is at once.
* ``ardupilot`` (4.x names, with either battery) -- low when the voltage under load is below BATT_LOW_VOLT
  for BATT_LOW_TIMER s (0: at once) or the remaining mAh below BATT_LOW_MAH; critical the same with
  BATT_CRT_*; 0 disables a threshold.  "Battery 1 is low 14.02V used 4650 mAh", then the action of
  BATT_FS_LOW_ACT / BATT_FS_CRT_ACT: 0 none, 1 land, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or land,
  5 terminate (disarm, so it falls).  The emulator has no SmartRTL, so 3 returns and 4 lands.  Landed
  (armed on the ground) any action disarms, as ``Copter::should_disarm_on_failsafe``.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim_vehicles.battery import Battery

NONE, LOW, CRITICAL, EMERGENCY = 0, 1, 2, 3
# MAV_SEVERITY
SEV_EMERGENCY, SEV_CRITICAL, SEV_WARNING = 0, 2, 4
# what a verdict asks the autopilot to do
RTL, LAND, DISARM = "rtl", "land", "disarm"
AC_ACTIONS = {1: LAND, 2: RTL, 3: RTL, 4: LAND, 5: DISARM}  # BATT_FS_*_ACT -> what the emulator does
PX4_ACTIONS = (0, 2, 3)  # COM_LOW_BAT_ACT: warning, land at critical, return at critical / land at emergency


@dataclass
class BatteryWatch:
    """One vehicle's failsafe state: the level reached, the level acted on, ArduPilot's voltage timers."""

    level: int = NONE
    acted: int = NONE
    low_since: float | None = None
    critical_since: float | None = None

    def reset(self) -> None:
        self.level = self.acted = NONE
        self.low_since = self.critical_since = None


@dataclass(frozen=True)
class Verdict:
    """What the failsafe says (severity, text), does (RTL, LAND, DISARM or None), and why the mode changes."""

    texts: tuple[tuple[int, str], ...] = ()
    action: str | None = None
    why: str = ""


def check(
    rules: str,
    p: dict[str, float],
    battery: Battery,
    watch: BatteryWatch,
    now: float,
    in_air: bool,
    mode_is_land: bool = False,
) -> Verdict | None:
    """This tick's verdict of an armed vehicle under ``rules`` (flat, px4, ardupilot), or None."""
    if rules == "ardupilot":
        return _ardupilot(p, battery, watch, now, in_air)
    if rules == "px4":
        return _px4(p, battery, watch, in_air)
    return _flat(p, battery, watch, in_air, mode_is_land)


def _flat(
    p: dict[str, float], battery: Battery, watch: BatteryWatch, in_air: bool, landing: bool
) -> Verdict | None:
    if not in_air:
        return None
    soc = battery.remaining
    if soc < p["BAT_CRIT_THR"] and watch.level < CRITICAL:
        watch.level = watch.acted = CRITICAL
        return Verdict(action=LAND, why="Failsafe: battery critical, landing")
    if soc < p["BAT_LOW_THR"] and watch.level < LOW:
        watch.level = watch.acted = LOW
        return None if landing else Verdict(action=RTL, why="Failsafe: battery low, RTL")
    return None


def px4_level(p: dict[str, float], remaining: float) -> int:
    """PX4's battery warning for a remaining fraction."""
    if remaining < p.get("BAT_EMERGEN_THR", -1.0):
        return EMERGENCY
    if remaining < p["BAT_CRIT_THR"]:
        return CRITICAL
    return LOW if remaining < p["BAT_LOW_THR"] else NONE


_PX4_TEXTS = {
    (LOW, 0): "Low battery level! Return advised", (LOW, 2): "Low battery level! Return advised",
    (LOW, 3): "Low battery level! Return advised",
    (CRITICAL, 0): "Critical battery level! Land advised", (CRITICAL, 2): "Critical battery level! Landing",
    (CRITICAL, 3): "Critical battery level! Returning",
    (EMERGENCY, 0): "Emergency battery level! Land now", (EMERGENCY, 2): "Emergency battery level! Landing",
    (EMERGENCY, 3): "Emergency battery level! Landing",
}  # fmt: skip
_PX4_SEVERITY = {LOW: SEV_WARNING, CRITICAL: SEV_CRITICAL, EMERGENCY: SEV_EMERGENCY}


def _px4(p: dict[str, float], battery: Battery, watch: BatteryWatch, in_air: bool) -> Verdict | None:
    act = int(p["COM_LOW_BAT_ACT"])
    act = act if act in PX4_ACTIONS else 0
    level = px4_level(p, battery.remaining)
    texts: tuple[tuple[int, str], ...] = ()
    if level > watch.level:
        watch.level = level
        texts = ((_PX4_SEVERITY[level], _PX4_TEXTS[(level, act)]),)
    action, why = None, ""
    if in_air and watch.level > watch.acted:
        watch.acted = watch.level
        if act == 2 and watch.level >= CRITICAL:
            action, why = LAND, "Failsafe: battery critical, landing"
        elif act == 3 and watch.level == CRITICAL:
            action, why = RTL, "Failsafe: battery critical, RTL"
        elif act == 3 and watch.level == EMERGENCY:
            action, why = LAND, "Failsafe: battery emergency, landing"
    return Verdict(texts, action, why) if texts or action else None


def ardupilot_conditions(
    p: dict[str, float], battery: Battery, voltage: float
) -> tuple[bool, bool, bool, bool]:
    """(low voltage, low capacity, critical voltage, critical capacity) now, as ``check_failsafe_types``."""
    mah = battery.remaining_mah
    low_v = p["BATT_LOW_VOLT"] > 0.0 and voltage < p["BATT_LOW_VOLT"]
    low_c = p["BATT_LOW_MAH"] > 0.0 and mah < p["BATT_LOW_MAH"]
    crit_v = p["BATT_CRT_VOLT"] > 0.0 and voltage < p["BATT_CRT_VOLT"]
    crit_c = p["BATT_CRT_MAH"] > 0.0 and mah < p["BATT_CRT_MAH"]
    return low_v, low_c, crit_v, crit_c


def _since(start: float | None, holds: bool, now: float) -> float | None:
    """When a voltage condition began: kept while it holds, forgotten when it stops (its timer restarts)."""
    if not holds:
        return None
    return now if start is None else start


def _ardupilot(
    p: dict[str, float], battery: Battery, watch: BatteryWatch, now: float, in_air: bool
) -> Verdict | None:
    low_v, low_c, crit_v, crit_c = ardupilot_conditions(p, battery, battery.voltage)
    timer = max(0.0, p["BATT_LOW_TIMER"])
    watch.low_since = _since(watch.low_since, low_v, now)
    watch.critical_since = _since(watch.critical_since, crit_v, now)
    low_v = watch.low_since is not None and now - watch.low_since >= timer - 1e-9
    crit_v = watch.critical_since is not None and now - watch.critical_since >= timer - 1e-9
    level = CRITICAL if crit_v or crit_c else LOW if low_v or low_c else NONE
    if level <= watch.level:
        return None
    watch.level = watch.acted = level
    name, param = ("critical", "BATT_FS_CRT_ACT") if level == CRITICAL else ("low", "BATT_FS_LOW_ACT")
    texts = [(SEV_WARNING, f"Battery 1 is {name} {battery.voltage:.2f}V used {battery.consumed_mah:.0f} mAh")]
    action = AC_ACTIONS.get(int(p[param]))
    if action is None:
        return Verdict(tuple(texts))
    texts.append((SEV_WARNING, "Battery Failsafe"))
    if not in_air:
        action = DISARM
    why = {RTL: "Battery failsafe: RTL", LAND: "Battery failsafe: landing", DISARM: ""}[action]
    return Verdict(tuple(texts), action, why)


def prearm_refusal(rules: str, p: dict[str, float], battery: Battery, watch: BatteryWatch) -> str | None:
    """Why the battery forbids arming (a PreArm or "Arming denied" text), or None."""
    if rules == "ardupilot":
        low_v, low_c, crit_v, crit_c = ardupilot_conditions(p, battery, battery.resting_voltage)
        if low_v or crit_v:
            return "PreArm: Battery 1 low voltage failsafe"
        if low_c or crit_c:
            return "PreArm: Battery 1 low capacity failsafe"
        return "PreArm: Battery failsafe" if watch.level > NONE else None
    return None if battery.remaining > p["BAT_LOW_THR"] else "Arming denied: battery low"


def charge_state(rules: str, p: dict[str, float], battery: Battery, watch: BatteryWatch) -> int:
    """BATTERY_STATUS.charge_state (MAV_BATTERY_CHARGE_STATE: 1 OK, 2 LOW, 3 CRITICAL, 4 EMERGENCY)."""
    level = watch.level if rules == "ardupilot" else px4_level(p, battery.remaining)
    return 1 + level
