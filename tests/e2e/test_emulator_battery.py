"""The emulator's batteries: the realistic pack, each autopilot's failsafe, the ground crew, lying gauges, the fall.

Why both layers: the model and the failsafe rules are pure, so their thresholds are checked tick by tick
(unit); what a ground station sees of them -- SYS_STATUS, BATTERY_STATUS, STATUSTEXT, the mode change, the
truth log -- is checked on a real ``sim_vehicles spawn`` (e2e).  Packs of one or two simulated minutes
keep the flights short; times of vehicle events come from the truth log's simulated ``t``.
"""

from __future__ import annotations

import itertools
import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from emulator_harness import AGILE, emulator_config, flying
from waiting import observe_quiet_for, wait_until

from sim_vehicles.autopilot import ACCEPTED, DENIED, Autopilot, Fence, default_params
from sim_vehicles.battery import (
    CELL_CURVE,
    CLIMB,
    CRUISE,
    GROUND,
    HOVER,
    IDLE,
    Battery,
    Pack,
    battery_of,
    cell_voltage,
)
from sim_vehicles.battery_gauge import JUMP_POINTS, Gauge
from sim_vehicles.config import EmulatorConfig
from sim_vehicles.flavours import ARDUPILOT, PX4, EmulatedFlavour
from sim_vehicles.fleet import FleetSpec
from sim_vehicles.px4 import Mode
from sim_vehicles.testing import LAND_MODE, RTL_MODE, MavClient, fleet_command, take_off
from vehicles.core.config import ConfigError

unit, e2e = pytest.mark.unit, pytest.mark.e2e

DT = 0.05
SPEEDUP = 10.0
ERROR_SEVERITY = 3
UINT16_MAX = 65535


# ------------------------------------------------------------------ helpers
def make(flavour: EmulatedFlavour = PX4, **emu) -> Autopilot:
    """Vehicle 1 at (200, 200) with the realistic battery (two minutes unless ``battery_minutes`` says)."""
    cfg = EmulatorConfig(
        max_speed_up=10.0, max_speed_down=10.0, land_speed=3.0, **{"battery_minutes": 2.0, **emu}
    )
    fence = Fence(-50.0, -50.0, 450.0, 450.0, ceiling=250.0)
    return Autopilot(
        1,
        np.array([200.0, 200.0, 0.0]),
        default_params(cfg, 250.0, 1, flavour),
        fence,
        cfg.battery_flight_time,
        flavour=flavour,
        battery=battery_of(cfg),
        battery_swap_s=cfg.battery_swap_seconds,
    )


def run(ap: Autopilot, t: float, seconds: float, until=None) -> float:
    for _ in range(round(seconds / DT)):
        t += DT
        ap.tick(t, DT)
        if until is not None and until(ap):
            break
    return t


def hovering(ap: Autopilot, z: float = 20.0, t: float = 0.0) -> float:
    """Armed at ``t`` (GUIDED first for ArduCopter), taken off to ``z`` and holding there; the time reached."""
    if ap.flavour.takeoff_needs_guided:
        assert ap.set_mode(Mode.OFFBOARD, t) == ACCEPTED
    assert ap.arm() == ACCEPTED and ap.takeoff(z, t) == ACCEPTED
    t = run(ap, t, 30.0, until=lambda a: a.mode in (Mode.HOLD, Mode.OFFBOARD) and abs(a.pos[2] - z) < 0.2)
    return run(ap, t, 1.0)  # settled


def texts(ap: Autopilot) -> list[str]:
    return [text for _, text in ap.events]


def fired_at(ap: Autopilot, t: float, prefix: str, limit: float = 300.0) -> tuple[float, float, float]:
    """Tick until a STATUSTEXT starting ``prefix``; (time, the remaining its check read, the one before)."""
    history = [ap.battery.remaining, ap.battery.remaining]
    while not any(text.startswith(prefix) for text in texts(ap)):
        assert t < limit, f"no {prefix!r} by {t:.0f} s: {texts(ap)}"
        history.append(ap.battery.remaining)
        t = run(ap, t, DT)
    return t, history[-1], history[-2]


def read_truth(path: Path) -> list[dict]:
    return [r for r in (json.loads(x) for x in path.read_text().splitlines() if x.strip()) if "tick" in r]


def rows_of(ticks: list[dict], sysid: int) -> list[tuple[float, dict]]:
    return [(r["t"], v) for r in ticks for v in r["vehicles"] if v["sysid"] == sysid]


def messages(client: MavClient, mtype: str, sysid: int, after: int = 0) -> list:
    return [m for n, m in client.inbox if n > after and m.get_type() == mtype and m.get_srcSystem() == sysid]


def param(client: MavClient, sysid: int, name: str, value: float | None = None, kind: int = 9) -> float:
    """PARAM_SET (``value``) or PARAM_REQUEST_READ: the value now in force, as sent (PX4 integers bytewise)."""
    mark = client.mark()
    if value is None:
        client.send(sysid, client.mav.param_request_read_encode(sysid, 1, name.encode(), -1))
    else:
        client.send(sysid, client.mav.param_set_encode(sysid, 1, name.encode(), value, kind))
    return client.wait(
        "PARAM_VALUE", sysid, pred=lambda m: m.param_id == name, after=mark, timeout=10
    ).param_value


def px4_int(value: int) -> float:
    """An INT32 parameter's value as PX4 carries it in PARAM_VALUE's float (bytewise)."""
    return float(np.array([value], dtype=np.int32).view(np.float32)[0])


def statustext(client: MavClient, sysid: int, prefix: str, after: int, timeout: float = 60.0):
    return client.wait(
        "STATUSTEXT", sysid, pred=lambda m: m.text.startswith(prefix), after=after, timeout=timeout
    )


# ------------------------------------------------------------------ 1. the model
@unit
def test_hover_from_full_lasts_battery_minutes_within_five_percent():
    pack = Pack(hover_s=3 * 60.0)
    battery, t = Battery(pack), 0.0
    while not battery.empty:
        battery.step(DT, HOVER)
        t += DT
    assert t == pytest.approx(180.0, rel=0.05)
    ap = make(battery_minutes=3.0)  # and as flown: the drain in a hover is 1/180 of the pack a second
    t0 = hovering(ap)
    r0 = ap.battery.remaining
    t1 = run(ap, t0, 30.0)
    assert (r0 - ap.battery.remaining) / (t1 - t0) == pytest.approx(1.0 / 180.0, rel=0.05)


@unit
def test_climbing_drains_faster_than_hovering_and_flying_across_a_little_more():
    pack = Pack()
    draw = {phase: pack.draw(phase) for phase in (IDLE, GROUND, HOVER, CRUISE, CLIMB)}
    assert draw[IDLE] < draw[GROUND] < draw[HOVER] < draw[CRUISE] < draw[CLIMB]
    assert draw[CRUISE] / draw[HOVER] == pytest.approx(1.1) and draw[CLIMB] / draw[HOVER] == pytest.approx(
        1.35
    )
    ap = make()
    assert ap.arm() == ACCEPTED and ap.takeoff(100.0, 0.0) == ACCEPTED
    t = run(ap, 0.0, 3.0)  # climbing at 10 m/s
    assert ap.state.vel[2] > 5.0
    r0 = ap.battery.remaining
    t = run(ap, t, 2.0)
    climb_rate = (r0 - ap.battery.remaining) / 2.0
    t = run(ap, t, 30.0, until=lambda a: a.mode is Mode.HOLD)
    t = run(ap, t, 1.0)
    r0 = ap.battery.remaining
    run(ap, t, 2.0)
    hover_rate = (r0 - ap.battery.remaining) / 2.0
    assert climb_rate == pytest.approx(1.35 * hover_rate, rel=0.02)


@unit
def test_lipo_voltage_curve_is_monotonic_with_a_cliff_below_ten_percent():
    grid = np.linspace(0.0, 1.0, 1001)
    volts = np.array([cell_voltage(x) for x in grid])
    assert np.all(np.diff(volts) >= 0.0)
    assert volts[0] == pytest.approx(3.30) and volts[-1] == pytest.approx(4.20)
    assert 3.7 <= cell_voltage(0.5) <= 3.9 and cell_voltage(0.15) == pytest.approx(3.72)
    steep = (cell_voltage(0.10) - cell_voltage(0.0)) / 0.10
    middle = (cell_voltage(0.80) - cell_voltage(0.20)) / 0.60
    assert steep > 5.0 * middle
    assert [x for x, _ in CELL_CURVE] == sorted(x for x, _ in CELL_CURVE)
    battery = Battery.charged(Pack(cells=4), 0.5)
    battery.step(1.0, HOVER)  # under load the pack sags, by hover_sag a cell at the hover current
    assert battery.voltage == pytest.approx(battery.resting_voltage - 4 * 0.06)
    assert battery.time_remaining_s == pytest.approx(battery.remaining * 1800.0)


@unit
def test_the_default_flat_battery_drains_linearly_while_armed_and_px4_returns_at_bat_low_thr():
    ap = Autopilot(
        1,
        np.array([200.0, 200.0, 0.0]),
        default_params(EmulatorConfig(), 250.0, 1),
        Fence(-50.0, -50.0, 450.0, 450.0, ceiling=250.0),
        100.0,
        soc=0.5,
    )
    assert ap.battery.pack.flat and ap.soc == 0.5 and ap.battery_rules == "flat"
    t = run(ap, 0.0, 10.0)
    assert ap.soc == 0.5  # disarmed: nothing drawn
    assert ap.arm() == ACCEPTED
    t = run(ap, t, 10.0)  # armed on the ground: the one rate, 1/battery_flight_time a second
    assert ap.soc == pytest.approx(0.4, abs=1e-6)
    assert (
        ap.params["COM_LOW_BAT_ACT"] == 0
    )  # there to read and set, as on PX4, but the flat rule is simpler:
    assert ap.takeoff(20.0, t) == ACCEPTED
    run(ap, t, 30.0, until=lambda a: a.mode is Mode.RTL)
    assert ap.mode is Mode.RTL and ap.soc < 0.15 and "Failsafe: battery low, RTL" in texts(ap)
    assert EmulatorConfig().battery_minutes is None and EmulatorConfig().battery_swap_seconds == 0.0
    assert make(ARDUPILOT, battery_minutes=None).battery_rules == "ardupilot"  # ArduCopter's own, either way


# ------------------------------------------------------------------ 2. each flavour's failsafe
@unit
@pytest.mark.parametrize(
    "action, critical_mode, emergency_mode",
    [(0, None, None), (2, Mode.LAND, Mode.LAND), (3, Mode.RTL, Mode.LAND)],
)
def test_px4_warns_at_each_threshold_and_acts_by_com_low_bat_act(action, critical_mode, emergency_mode):
    ap = make(battery_low=0.8, battery_critical=0.7, battery_emergency=0.67, battery_low_action=action)
    assert ap.params["COM_LOW_BAT_ACT"] == action and ap.params["BAT_EMERGEN_THR"] == 0.67
    t = hovering(ap, 50.0)  # high enough that a landing at critical is still in the air at emergency
    for prefix, threshold, mode in (
        ("Low battery level!", 0.8, Mode.HOLD),
        ("Critical battery level!", 0.7, critical_mode or Mode.HOLD),
        ("Emergency battery level!", 0.67, emergency_mode or Mode.HOLD),
    ):
        t, read, before = fired_at(ap, t, prefix)
        assert read < threshold <= before, f"{prefix} fired at {read:.4f}, threshold {threshold}"
        assert ap.mode is mode and ap.in_air, (prefix, ap.mode)
        ap.events.clear()
    assert ap.in_failsafe


@unit
def test_px4_defaults_are_px4s_and_arming_is_refused_below_bat_low_thr():
    ap = make(battery_initial=0.12)
    p = ap.params
    assert (p["BAT_LOW_THR"], p["BAT_CRIT_THR"], p["BAT_EMERGEN_THR"], p["COM_LOW_BAT_ACT"]) == (
        0.15,
        0.07,
        0.05,
        0,
    )
    assert p["BAT1_CAPACITY"] == 5000.0 and p["BAT1_N_CELLS"] == 4.0
    assert ap.arm() == DENIED and texts(ap)[-1] == "Arming denied: battery low"


@unit
def test_ardupilot_low_voltage_must_last_batt_low_timer_then_rtl():
    ap = make(ARDUPILOT, battery_fs_low_action=2)
    p = ap.params
    assert p["BATT_LOW_VOLT"] == pytest.approx(14.0) and p["BATT_LOW_TIMER"] == 10.0
    assert (p["BATT_CRT_VOLT"], p["BATT_LOW_MAH"], p["BATT_CRT_MAH"], p["BATT_FS_CRT_ACT"]) == (0, 0, 0, 0)
    assert "BAT_LOW_THR" not in p and p["BATT_CAPACITY"] == 5000.0
    t = hovering(ap)
    p["BATT_LOW_VOLT"] = 15.4
    below = None
    while not any(x.startswith("Battery 1 is low") for x in texts(ap)):
        if below is None and ap.battery.voltage < 15.4:
            below = t
        t = run(ap, t, DT)
        assert t < 120.0
    assert below is not None and t - below == pytest.approx(10.0, abs=2 * DT)
    low = next(x for x in texts(ap) if x.startswith("Battery 1 is low"))
    assert re.fullmatch(r"Battery 1 is low 1[45]\.\d\dV used \d+ mAh", low), low
    assert "Battery Failsafe" in texts(ap) and ap.mode is Mode.RTL and ap.in_failsafe
    assert ap.battery_refusal() is not None  # and no arming until a new pack


@unit
def test_ardupilot_mah_thresholds_are_remaining_mah_at_once_critical_lands():
    ap = make(ARDUPILOT, battery_low_mah=4000.0, battery_critical_mah=3500.0, battery_fs_critical_action=1)
    t = hovering(ap)
    t, read, before = fired_at(ap, t, "Battery 1 is low")
    assert read * 5000 < 4000 <= before * 5000 and ap.mode is Mode.OFFBOARD  # BATT_FS_LOW_ACT 0: a warning
    assert "Battery Failsafe" not in texts(ap)
    t, read, before = fired_at(ap, t, "Battery 1 is critical")
    assert read * 5000 < 3500 <= before * 5000 and ap.mode is Mode.LAND and "Battery Failsafe" in texts(ap)


@unit
def test_ardupilot_terminate_in_the_air_drops_it_and_any_action_on_the_ground_disarms():
    ap = make(ARDUPILOT, battery_low_mah=4500.0, battery_fs_low_action=5)
    t = hovering(ap)
    run(ap, t, 60.0, until=lambda a: not a.armed)
    assert not ap.armed and ap.pos[2] == 0.0 and ap.wrecked
    assert any(sev == ERROR_SEVERITY for sev, _ in ap.events)
    grounded = make(ARDUPILOT, battery_low_mah=4990.0, battery_fs_low_action=2)
    grounded.params["DISARM_DELAY"] = 0.0
    assert grounded.set_mode(Mode.OFFBOARD, 0.0) == ACCEPTED and grounded.arm() == ACCEPTED
    run(grounded, 0.0, 60.0, until=lambda a: not a.armed)
    assert not grounded.armed and "Battery failsafe: disarming" in texts(grounded) and not grounded.wrecked


# ------------------------------------------------------------------ 3. the ground crew, the fall, the gauges
@unit
def test_the_crew_swaps_only_after_landing_disarming_and_s_seconds():
    ap = make(battery_initial=0.9, battery_swap_seconds=20.0)
    t = run(ap, 0.0, 30.0)
    assert ap.battery.remaining < 0.9  # standing since boot is no landing: no swap
    t = hovering(ap, t=t)
    t = run(ap, t, 5.0)
    assert ap.land() == ACCEPTED
    t = run(ap, t, 60.0, until=lambda a: not a.armed)
    disarmed, used = t, ap.battery.remaining
    t = run(ap, t, 19.5)
    assert ap.battery.remaining <= used and "Battery swapped: full pack fitted" not in texts(ap)
    t = run(ap, t, 1.0, until=lambda a: a.battery.remaining == 1.0)
    assert ap.battery.remaining == 1.0 and ap.battery.consumed_mah == 0.0
    assert (
        t - disarmed == pytest.approx(20.0, abs=2 * DT)
        and texts(ap)[-1] == "Battery swapped: full pack fitted"
    )
    assert ap.arm() == ACCEPTED  # armed on the ground it stays on its pack
    run(ap, t, 30.0)
    assert ap.battery.remaining < 1.0


@unit
def test_an_empty_pack_in_the_air_stops_the_motors_and_the_wreck_never_arms():
    ap = make(battery_minutes=0.5)
    t = hovering(ap)
    run(ap, t, 60.0, until=lambda a: not a.armed)
    assert ap.battery.empty and not ap.armed and ap.pos[2] == 0.0 and not ap.in_air
    assert (ERROR_SEVERITY, "Battery empty: motors stopped, falling") in ap.events
    assert ap.arm(force=True) != ACCEPTED and texts(ap)[-1] == "Arming denied: vehicle crashed"


@unit
def test_each_gauge_fault_reports_what_it_says_while_the_truth_drains():
    def flight(fault: str) -> tuple[list, Battery]:
        battery, gauge, seen = Battery(Pack(hover_s=100.0)), Gauge(fault), []
        for tick in range(2400):  # 10 s on the ground, then hover until empty (and on)
            battery.step(DT, GROUND if tick < 200 else HOVER)
            gauge.observe(battery, in_air=tick >= 200)
            seen.append((battery.remaining, gauge.reading(battery)))
        return seen, battery

    for fault in ("none", "minus-one", "jump", "contradict", "stuck"):
        seen, battery = flight(fault)
        assert battery.empty, fault  # the truth drains the same under every gauge
        truth = [t for t, _ in seen]
        if fault == "none":
            assert all(r is None for _, r in seen)
            continue
        reported = [r.remaining for _, r in seen]
        assert seen[-1][1].volts == pytest.approx(battery.voltage)  # the voltage is the true one
        if fault == "minus-one":
            assert all(x is None for x in reported) and seen[-1][1].volts < 13.3
        elif fault == "jump":
            ups = [b - a for a, b in itertools.pairwise(reported) if b > a]
            assert len(ups) == 1 and ups[0] == pytest.approx(JUMP_POINTS, abs=0.01)
            assert reported[-1] == pytest.approx(JUMP_POINTS)  # then it drains on, 30 points high
        elif fault == "contradict":
            assert min(reported) >= 0.74 and seen[-1][1].volts < 13.3  # high while the voltage says empty
        else:
            frozen = truth[200]
            assert all(x == frozen for x in reported[200:]) and reported[:200] == truth[:200]


@unit
def test_battery_fault_flags_are_checked_before_anything_opens():
    from sim_vehicles.cli import parse_battery_fault
    from sim_vehicles.config import EmulatorFileConfig

    assert parse_battery_fault("3:stuck") == (3, "stuck")
    for bad in ("3", "x:none", "0:none", "3:"):
        with pytest.raises(ConfigError):
            parse_battery_fault(bad)
    cfg = EmulatorFileConfig()
    FleetSpec(count=2, battery_faults=((2, "jump"),)).check(cfg)
    for faults in (((3, "none"),), ((1, "lies"),), ((1, "none"), (1, "stuck"))):
        with pytest.raises(ConfigError):
            FleetSpec(count=2, battery_faults=faults).check(cfg)


@e2e
def test_spawn_refuses_a_fault_of_no_vehicle_with_exit_status_2():
    done = subprocess.run(
        [*fleet_command(), "spawn", "--count", "1", "--battery-fault", "4:none"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2 and "--battery-fault 4:none" in done.stderr


# ------------------------------------------------------------------ 4. over the wire
@e2e
def test_px4_reports_the_pack_in_both_messages_and_its_failsafe_returns_then_lands(tmp_path):
    truth = tmp_path / "truth.jsonl"
    client = MavClient()
    cfg = emulator_config(tmp_path, {**AGILE, "status_hz": 2.0})
    with flying(tmp_path, client, cfg, SPEEDUP, 1, "--battery-minutes", "2", "--truth-log", str(truth)):
        assert param(client, 1, "COM_LOW_BAT_ACT") == px4_int(0)
        assert param(client, 1, "BAT_EMERGEN_THR") == pytest.approx(0.05)
        take_off(client, 1, 10.0)
        hover = client.mark()
        client.wait("BATTERY_STATUS", 1, pred=lambda m: m.battery_remaining <= 85, after=hover, timeout=60)
        status, battery = client.latest("SYS_STATUS", 1), client.latest("BATTERY_STATUS", 1)
        # the action first, then the thresholds from the lowest up: none may fire before its action is set
        assert param(client, 1, "COM_LOW_BAT_ACT", px4_int(3), kind=6) == px4_int(3)
        for name, value in (("BAT_EMERGEN_THR", 0.6), ("BAT_CRIT_THR", 0.65), ("BAT_LOW_THR", 0.75)):
            assert param(client, 1, name, value) == pytest.approx(value)
        mark = client.mark()
        for prefix, mode in (
            ("Low battery level!", None),
            ("Critical battery level!", RTL_MODE),
            ("Emergency battery level!", LAND_MODE),
        ):
            statustext(client, 1, prefix, mark)
            if mode is not None:
                client.wait(
                    "HEARTBEAT", 1, pred=lambda m, mode=mode: m.custom_mode == mode, after=mark, timeout=30
                )
        client.wait("HEARTBEAT", 1, pred=lambda m: not m.base_mode & 128, after=mark, timeout=120)
        reports = messages(client, "BATTERY_STATUS", 1, hover)
    client.close()
    # both messages say the same pack: voltage in mV (the pack in the first cell), current in cA, percent
    assert battery.voltages[0] == pytest.approx(status.voltage_battery, abs=30)
    assert list(battery.voltages[1:]) == [UINT16_MAX] * 9 and 14_000 < status.voltage_battery < 16_800
    assert (
        battery.current_battery == pytest.approx(status.current_battery, rel=0.05)
        and 14_000 < battery.current_battery
    )
    assert abs(battery.battery_remaining - status.battery_remaining) <= 1
    assert battery.current_consumed == pytest.approx(5000 * (100 - battery.battery_remaining) / 100, abs=60)
    assert battery.energy_consumed > 0 and battery.time_remaining > 0
    hovered = [m for m in reports if m.battery_remaining > 76 and m.current_battery == 15_000]  # 150 A: hover
    assert len(hovered) > 20 and all(b.voltages[0] <= a.voltages[0] for a, b in itertools.pairwise(hovered))
    assert hovered[0].voltages[0] - hovered[-1].voltages[0] > 500  # falling as the pack empties
    assert {m.charge_state for m in reports} >= {1, 2, 3, 4}
    rows = rows_of(
        read_truth(truth), 1
    )  # the true drain in the hover, and where the failsafe changed the mode
    holding = [(t, v["battery"]) for t, v in rows if v["mode"] == "HOLD" and v["pos"][2] > 9.5 and v["armed"]]
    (t0, b0), (t1, b1) = holding[5], holding[-1]
    assert (b0 - b1) / (t1 - t0) == pytest.approx(1.0 / 120.0, rel=0.05)
    rtl = next(v["battery"] for _, v in rows if v["mode"] == "RTL")
    land = next(v["battery"] for _, v in rows if v["mode"] == "LAND")
    assert 0.64 < rtl < 0.65 and 0.59 < land < 0.60


@e2e
def test_ardupilot_reports_on_request_and_its_failsafe_warns_and_returns(tmp_path):
    client = MavClient()
    cfg = emulator_config(tmp_path, {**AGILE, "battery_minutes": 2.0})
    with flying(tmp_path, client, cfg, SPEEDUP, 1, "--autopilot", "ardupilot"):
        client.pump(0.5)
        assert not messages(client, "SYS_STATUS", 1) and not messages(client, "BATTERY_STATUS", 1)
        for stream in (2, 12):  # EXTENDED_STATUS, EXTRA3
            client.send(1, client.mav.request_data_stream_encode(1, 1, stream, 2, 1))
        battery = client.wait("BATTERY_STATUS", 1, timeout=30)
        assert battery.time_remaining == 0 and battery.battery_remaining == 100
        assert param(client, 1, "BATT_LOW_VOLT") == pytest.approx(14.0)
        assert param(client, 1, "BATT_CAPACITY") == 5000.0
        assert param(client, 1, "BATT_LOW_MAH", 3800.0) == 3800.0
        assert param(client, 1, "BATT_FS_LOW_ACT", 2.0) == 2.0
        mark = client.mark()
        assert client.command(1, 176, 1, 4) == ACCEPTED  # GUIDED
        assert client.command(1, 400, 1) == ACCEPTED
        assert client.command(1, 22, 0, 0, 0, 0, 0, 0, 10.0) == ACCEPTED
        low = statustext(client, 1, "Battery 1 is low", mark)
        statustext(client, 1, "Battery Failsafe", mark)
        hb = client.wait("HEARTBEAT", 1, pred=lambda m: m.custom_mode == 6, after=mark, timeout=30)  # RTL
        status = client.latest("SYS_STATUS", 1)
        battery = client.latest("BATTERY_STATUS", 1)
    client.close()
    used = int(re.fullmatch(r"Battery 1 is low 1[456]\.\d\dV used (\d+) mAh", low.text).group(1))
    assert 1200 <= used <= 1300 and hb.system_status == 5  # MAV_STATE_CRITICAL
    assert battery.time_remaining == 0 and battery.voltages[0] == pytest.approx(
        status.voltage_battery, abs=30
    )
    assert battery.charge_state == 2  # LOW


@e2e
def test_the_crew_swaps_a_landed_disarmed_vehicle_after_s_seconds(tmp_path):
    truth = tmp_path / "truth.jsonl"
    client = MavClient()
    cfg = emulator_config(tmp_path, {**AGILE, "battery_initial": 0.9})
    args = ("--battery-minutes", "2", "--battery-swap-seconds", "20", "--truth-log", str(truth))
    with flying(tmp_path, client, cfg, SPEEDUP, 1, *args):
        mark = client.mark()

        def swapped() -> bool:
            client.pump(0.0)
            return any("swapped" in text for text in client.statustexts(1, mark))

        observe_quiet_for(3.0, "a swap before any flight (30 simulated s, 1.5 x the crew's 20 s)", swapped)
        take_off(client, 1, 10.0)
        assert client.command(1, 21) == ACCEPTED
        landed = client.mark()
        client.wait("HEARTBEAT", 1, pred=lambda m: not m.base_mode & 128, after=landed, timeout=60)
        statustext(client, 1, "Battery swapped", landed)
        full = client.wait(
            "SYS_STATUS", 1, pred=lambda m: m.battery_remaining == 100, after=landed, timeout=10
        )
        battery = client.latest("BATTERY_STATUS", 1)
    client.close()
    assert (
        full.voltage_battery > 16_700 and battery.current_consumed == 0 and battery.battery_remaining == 100
    )
    rows = rows_of(read_truth(truth), 1)
    armed_at = next(t for t, v in rows if v["armed"])
    assert all(v["battery"] < 0.9 for t, v in rows if t >= armed_at and v["armed"])
    disarmed = next(t for t, v in rows if t > armed_at and not v["armed"])
    swapped = next(t for t, v in rows if v["battery"] == 1.0)
    assert swapped - disarmed == pytest.approx(20.0, abs=0.2)


@e2e
def test_lying_gauges_report_their_lie_while_the_truth_drains_and_an_empty_pack_falls(tmp_path):
    truth = tmp_path / "truth.jsonl"
    client = MavClient()
    # a 1000 mAh pack: a one-minute hover is 60 A, within BATTERY_STATUS.current_battery's int16 of cA
    cfg = emulator_config(
        tmp_path, {**AGILE, "status_hz": 2.0, "telemetry_hz": 2.0, "battery_capacity_mah": 1000.0}
    )
    faults = [
        arg
        for i, kind in enumerate(("none", "minus-one", "jump", "contradict", "stuck"), 1)
        for arg in ("--battery-fault", f"{i}:{kind}")
    ]
    with flying(
        tmp_path, client, cfg, SPEEDUP, 6, "--battery-minutes", "1", "--truth-log", str(truth), *faults
    ):
        for sysid in range(1, 7):
            take_off(client, sysid, 10.0)
        for sysid in range(1, 7):
            fell = statustext(client, sysid, "Battery empty", 0, timeout=60)
            assert fell.severity == ERROR_SEVERITY
        wait_until(
            lambda: (
                client.pump(0.05) or all(not client.last("HEARTBEAT", s).base_mode & 128 for s in range(1, 7))
            ),
            "every vehicle disarmed",
        )
        mark = client.mark()
        assert client.command(6, 400, 1, 21196) != ACCEPTED  # the wreck does not arm, not even forced
        assert any("crashed" in t for t in client.statustexts(6, mark))
    client.close()
    ticks = read_truth(truth)
    for sysid in range(1, 7):  # the truth: drained to nothing under every gauge, then on the ground
        rows = rows_of(ticks, sysid)
        charge = [v["battery"] for _, v in rows]
        assert all(b <= a + 1e-9 for a, b in itertools.pairwise(charge)) and charge[-1] == 0.0
        empty = next(i for i, b in enumerate(charge) if b == 0.0)
        after = rows[min(empty + 1, len(rows) - 1)][1]
        assert after["pos"][2] == 0.0 and not after["armed"]
    status = {s: messages(client, "SYS_STATUS", s) for s in range(1, 7)}
    reports = {s: messages(client, "BATTERY_STATUS", s) for s in range(1, 7)}
    assert not reports[1] and status[1]  # no battery monitor: no BATTERY_STATUS, unknowns in SYS_STATUS
    assert all(
        (m.battery_remaining, m.voltage_battery, m.current_battery) == (-1, UINT16_MAX, -1) for m in status[1]
    )
    assert all(not m.onboard_control_sensors_present & 0x2000000 for m in status[1])
    assert all(m.battery_remaining == -1 and 12_000 < m.voltage_battery < 16_800 for m in status[2])
    assert all(m.battery_remaining == -1 for m in reports[2])
    jumps = [
        b.battery_remaining - a.battery_remaining
        for a, b in zip(reports[3], reports[3][1:])
        if b.battery_remaining > a.battery_remaining
    ]
    assert len(jumps) == 1 and 29 <= jumps[0] <= 31
    flying4 = [m for m in reports[4] if m.current_battery > 3000]
    assert min(m.battery_remaining for m in flying4) >= 74 and flying4[-1].voltages[0] < 13_400
    flying5 = [m for m in reports[5] if m.current_battery > 3000]
    assert len({m.battery_remaining for m in flying5[3:]}) == 1 and flying5[-1].voltages[0] < 13_400
    honest = [m.battery_remaining for m in reports[6] if m.current_battery > 3000]
    assert honest[-1] <= 2 and all(b <= a for a, b in itertools.pairwise(honest))  # the truth, draining
