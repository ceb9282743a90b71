"""ArduCopter's own battery as the judge: a small pack runs down mid-mission, the GCS brings the vehicle home first.

One ArduCopter 4.0.7 SITL with a small simulated battery (``BATT_CAPACITY`` 3000 mAh) flies a mission longer
than the pack lasts.  How 4.0.7's SITL simulates it (libraries/AP_HAL_SITL/SITL_State.cpp: the "simple
battery" of every frame whose flight model gives none, as the ``+`` quad's does not): its analog monitor
(``BATT_MONITOR 4``, BATT_VOLT_MULT 10.1, BATT_AMP_PERVLT 17 -- a 3DR power brick) reads ``SIM_BATT_VOLTAGE``
(12.6 V) less 0.7 V at full throttle, and 50 A at full throttle: ~20 A and 12.2 V in the hover (measured here).
The autopilot integrates the current into the mAh it has used, and reports 1 - used / BATT_CAPACITY as
SYS_STATUS.battery_remaining; its voltage never falls with the charge (no discharge curve in 4.0; no
SIM_BATT_CAP_AH), so ArduPilot's voltage failsafe cannot fire in this SITL (11.9 V at full throttle) and its mAh
one can: the backstop the GCS sets before take-off, BATT_LOW_MAH / BATT_CRT_MAH (15 % / 7 % of BATT_CAPACITY) with
BATT_FS_LOW_ACT / BATT_FS_CRT_ACT = land, besides BATT_LOW_VOLT / BATT_CRT_VOLT at 3.5 / 3.4 V a cell (10.5 /
10.2 V: the cells counted from the 12.59 V it reports on the ground).

The pad is 113 m from the root node the vehicle hovers at (104 m), so the way home is the whole of the GCS's
return: down in its column to the return altitude, across at it, LAND on the pad, disarmed.  From the journal, the
tlog (the vehicle's own messages) and the exit: one ``battery_return`` on ArduPilot's own report (believed, not
estimated), the vehicle down on its pad and disarmed, exit 0 with "no vehicle left in the plan (every battery
spent, no spare left)", no STATUSTEXT of the autopilot's low-battery failsafe, the lowest charge it reported
airborne no lower than ``battery_reserve`` - 0.05, and the backstop read back on board below the reserve.

Timing (wall, at x5, measured): boot, EKF and arming ~9 s, the climb to the root ~22 s, ~10 s there (~55 steps),
the return ~27 s: ~70 s in all.
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import pytest
from sitl_flight import ORIGIN, fly
from sitl_harness import sitl

from gcs.fleet.frames import RegionFrame

pytestmark = pytest.mark.sitl

RESERVE = 0.25  # [gcs] battery_reserve (the default)
CAPACITY_MAH = 2500  # ~7.5 min of hover at SITL's ~20 A (its own default is 3300): the mission outlasts it
SPEEDUP = 5
STEPS = 300  # ~1 s each at the root (one vehicle, no targets seen): longer than the pack
PAD = (100.0, 100.0)  # the home pad in the region frame: 113 m from the root's column at the field's centre
RETURN_ALT = 9.0  # the default's return altitude: under the leaves (13 m) by separation_m + 1 m
FAILSAFE_TEXT = re.compile(r"battery failsafe|low battery|battery \d+ is (low|critical)", re.IGNORECASE)


def _config(tmp_path: Path) -> Path:
    """The embedded default, ending at once when nobody is left (no wait for a battery swap: no crew here)."""
    from vehicles.core.config import LIVE_DEFAULT_CONFIG

    out = tmp_path / "battery.toml"
    out.write_text(
        LIVE_DEFAULT_CONFIG.read_text().replace(
            "[gcs]\n", f"[gcs]\nbattery_reserve = {RESERVE}\nbattery_swap_wait_s = 0.0\n", 1
        )
    )
    return out


def _home() -> str:
    lat, lon, _ = RegionFrame(ORIGIN).to_geodetic((*PAD, 0.0))
    return f"{lat:.7f},{lon:.7f},{ORIGIN.alt:g},0"


def _vehicle_side(tlog: Path) -> dict:
    """The vehicle's own messages (sysid 1, component 1): battery while airborne, track, texts, modes."""
    from pymavlink import mavutil  # (MAVLINK20=1 set by the caller: the dialect is chosen when the log opens)

    frame = RegionFrame(ORIGIN)
    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    armed, rel_alt = False, 0.0
    out: dict[str, list] = {"battery": [], "texts": [], "track": [], "modes": []}
    while (m := conn.recv_match()) is not None:
        if m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
            continue
        kind, t = m.get_type(), m._timestamp
        if kind == "HEARTBEAT" and m.autopilot == 3:
            armed = bool(m.base_mode & 128)
            out["modes"].append((t, int(m.custom_mode), armed))
        elif kind == "GLOBAL_POSITION_INT" and (m.lat or m.lon):
            rel_alt = m.relative_alt / 1000.0
            e, n, _ = frame.to_enu(m.lat / 1e7, m.lon / 1e7, ORIGIN.alt)
            out["track"].append((t, e, n, rel_alt, armed))
        elif kind == "SYS_STATUS" and armed and rel_alt > 1.0:
            out["battery"].append((t, m.battery_remaining / 100.0, m.voltage_battery / 1000.0))
        elif kind == "STATUSTEXT":
            out["texts"].append((t, str(m.text)))
    return out


def test_a_small_pack_is_brought_home_by_the_gcs_before_arducopter_s_own_failsafe(tmp_path, monkeypatch):
    started = time.monotonic()
    with sitl("4.0.7", 1, speedup=SPEEDUP, home=_home(), params={"BATT_CAPACITY": CAPACITY_MAH}) as vehicle:
        flight = fly(
            tmp_path / "logs",
            [vehicle],
            "--vehicles",
            "1",
            "--steps",
            str(STEPS),
            "--config",
            str(_config(tmp_path)),
            timeout=300,
        )
        assert vehicle.alive, vehicle.crashed()
        assert "Floating point exception" not in vehicle.text()
    wall = time.monotonic() - started
    assert flight.code == 0, flight.explain()
    assert "no vehicle left in the plan (every battery spent, no spare left)" in flight.gcs.stdout, (
        flight.explain()
    )
    end = flight.records("end")[-1]
    assert end["code"] == 0 and end["end_reason"].endswith("(every battery spent, no spare left)"), end
    steps = len(flight.records("step"))
    assert 10 <= steps < STEPS, steps  # a mission flown at the root, ended by the battery, not by the steps

    # the backstop on board, read back: ArduPilot's own failsafe sits below the GCS's reserve
    params = {k: v["vehicle"] for k, v in flight.summary["onboard"]["1"]["params"].items()}
    assert params["BATT_FS_LOW_ACT"] == 1 and params["BATT_FS_CRT_ACT"] == 1, params  # land
    assert params["BATT_LOW_MAH"] == round(0.15 * CAPACITY_MAH) < RESERVE * CAPACITY_MAH, params
    assert params["BATT_CRT_MAH"] == round(0.07 * CAPACITY_MAH), params
    assert params["BATT_LOW_VOLT"] == pytest.approx(3 * 3.5) and params["BATT_CRT_VOLT"] == pytest.approx(
        3 * 3.4
    )

    # the GCS's planned return, on ArduPilot's own percentage (believed: not an estimate)
    (ret,) = flight.records("battery_return")
    assert ret["sysid"] == 1 and ret["source"] == "reported" and ret["remaining"] > RESERVE, ret
    (done,) = flight.records("homing_done")
    assert done["how"] == "at its pad", done
    (landed,) = flight.records("landed_home")
    assert landed["sysid"] == 1 and landed["remaining"] >= RESERVE - 0.05, landed
    assert "battery not believed" not in (flight.log_dir / "gcs.log").read_text()

    monkeypatch.setenv("MAVLINK20", "1")  # the tlog holds MAVLink 2 frames (SERIAL0_PROTOCOL 2)
    seen = _vehicle_side(flight.log_dir / "mission.tlog")
    failsafe = [text for _, text in seen["texts"] if FAILSAFE_TEXT.search(text)]
    assert failsafe == [], failsafe
    lowest = min(b for _, b, _ in seen["battery"])
    assert lowest >= RESERVE - 0.05, (lowest, seen["battery"][-5:])

    # the way home: down in the root's column, across at the return altitude, down on the pad, disarmed
    column = ret["position"][:2]  # where it was when the GCS sent it home: at the root
    assert math.hypot(column[0] - PAD[0], column[1] - PAD[1]) > 100.0, ret
    home_way = [p for p in seen["track"] if p[0] >= ret["wall"] and p[4] and p[3] > 1.0]
    off_column = [p for p in home_way if math.hypot(p[1] - column[0], p[2] - column[1]) > 3.0]
    assert off_column, "it never left the root's column"
    assert max(p[3] for p in off_column) <= RETURN_ALT + 2.0, max(off_column, key=lambda p: p[3])
    _, e, n, alt, armed = seen["track"][-1]
    assert not armed and alt < 1.0 and math.hypot(e - PAD[0], n - PAD[1]) < 2.0, (e, n, alt, armed)
    land = [t for t, mode, _ in seen["modes"] if mode == 9]  # LAND: only the GCS's, once over its pad
    assert land and land[0] >= done["wall"], (land[:1], done)

    print(
        f"\nreturn at {ret['t']:.0f} s (journal, wall) with {ret['remaining']:.0%} reported ({ret['why']}); "
        f"landed with {landed['remaining']:.0%}; lowest airborne {lowest:.0%}; hover "
        f"{min(v for _, _, v in seen['battery']):.2f} V; test wall time {wall:.0f} s"
    )
