"""The autopilot state machine on simulated time, driven step by step (no sockets)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_vehicles.autopilot import ACCEPTED, DENIED, Autopilot, Fence, Setpoint, default_params
from sim_vehicles.config import EmulatorConfig
from sim_vehicles.kinematics import Goal
from sim_vehicles.px4 import Mode

pytestmark = pytest.mark.unit

DT = 0.05


def make(**emu) -> Autopilot:
    cfg = EmulatorConfig(max_speed_up=10.0, max_speed_down=10.0, land_speed=3.0, **emu)
    fence = Fence(-50.0, -50.0, 450.0, 450.0, ceiling=250.0)
    home = np.array([200.0, 200.0, 0.0])
    return Autopilot(
        1, home, default_params(cfg, 250.0, 1), fence, cfg.battery_flight_time, soc=cfg.battery_initial
    )


def run(ap: Autopilot, t0: float, seconds: float, until=None) -> float:
    """Tick from t0 for ``seconds`` (or until ``until(ap)``); returns the time reached."""
    t = t0
    for _ in range(int(round(seconds / DT))):
        t += DT
        ap.tick(t, DT)
        if until is not None and until(ap):
            break
    return t


def airborne(ap: Autopilot, z: float = 20.0) -> float:
    assert ap.arm() == ACCEPTED
    assert ap.takeoff(z, 0.0) == ACCEPTED and ap.mode is Mode.TAKEOFF
    t = run(ap, 0.0, 30.0, until=lambda a: a.mode is Mode.HOLD)
    assert ap.mode is Mode.HOLD and ap.pos[2] == pytest.approx(z, abs=0.2)
    return t


def offboard(ap: Autopilot, t: float, goal=(250.0, 220.0, 30.0)) -> Setpoint:
    sp = Setpoint(Goal(pos_xy=np.array(goal[:2]), pos_z=goal[2]), t, "local", {"x": 1})
    assert ap.offer_setpoint(sp, np.array(goal))
    assert ap.set_mode(Mode.OFFBOARD, t) == ACCEPTED
    return sp


def test_offboard_needs_a_stream_and_falls_back_to_hold_after_com_of_loss_t():
    ap = make(offboard_loss_timeout=1.5)
    t = airborne(ap)
    assert ap.set_mode(Mode.OFFBOARD, t) == DENIED
    sp = offboard(ap, t)
    # keep streaming for 5 s: it stays in OFFBOARD and flies to the goal
    for _ in range(50):
        t = run(ap, t, 0.1)
        sp.received = t
    assert ap.mode is Mode.OFFBOARD and np.linalg.norm(ap.pos - [250, 220, 30]) < 15
    last = t
    t = run(ap, t, 3.0, until=lambda a: a.mode is not Mode.OFFBOARD)
    assert ap.mode is Mode.HOLD
    assert 1.5 <= t - last <= 1.5 + 2 * DT
    assert any("offboard lost" in text for _, text in ap.events)


@pytest.mark.parametrize("action,mode", [(1, Mode.HOLD), (2, Mode.RTL), (3, Mode.LAND)])
def test_datalink_loss_runs_nav_dll_act(action, mode):
    ap = make(datalink_loss_timeout=5, datalink_loss_action=action)
    t = airborne(ap)
    ap.gcs_heartbeat(t)
    t = run(ap, t, 4.9)
    assert ap.mode is Mode.HOLD and not ap.datalink_lost
    t = run(ap, t, 0.3)
    assert ap.datalink_lost and ap.mode is mode and ap.in_failsafe
    ap.gcs_heartbeat(t)
    assert not ap.datalink_lost and ap.events[-1][1] == "Data link regained"


def test_no_datalink_failsafe_before_any_gcs_or_when_disabled():
    ap = make(datalink_loss_timeout=1)
    t = airborne(ap)
    run(ap, t, 5.0)
    assert ap.mode is Mode.HOLD  # never heard a GCS
    ap = make(datalink_loss_timeout=1, datalink_loss_action=0)
    t = airborne(ap)
    ap.gcs_heartbeat(t)
    run(ap, t, 5.0)
    assert ap.mode is Mode.HOLD and ap.datalink_lost


def test_rtl_returns_home_lands_and_disarms():
    ap = make(rtl_return_altitude=30.0)
    t = airborne(ap, 20.0)
    offboard(ap, t, (300.0, 260.0, 20.0))
    t = run(ap, t, 30.0)
    assert ap.return_to_launch() == ACCEPTED
    t = run(ap, t, 200.0, until=lambda a: not a.armed)
    assert not ap.armed and ap.mode is Mode.HOLD
    assert np.linalg.norm(ap.pos - ap.home) < 1.0
    texts = [text for _, text in ap.events]
    assert "Landing detected" in texts and "Disarmed after landing" in texts


def test_low_battery_rtl_then_critical_land_and_prearm_refusal():
    ap = make(battery_flight_time=100.0, battery_initial=0.3, battery_low=0.2, battery_critical=0.1)
    t = airborne(ap, 20.0)
    t = run(ap, t, 30.0, until=lambda a: a.mode is Mode.RTL)
    assert ap.mode is Mode.RTL and ap.soc < 0.2
    ap.set_mode(Mode.HOLD, t)  # the pilot insists on staying up
    t = run(ap, t, 30.0, until=lambda a: a.mode is Mode.LAND)
    assert ap.mode is Mode.LAND and ap.soc < 0.1
    run(ap, t, 60.0, until=lambda a: not a.armed)
    assert not ap.armed
    assert ap.arm() == DENIED and "battery" in ap.events[-1][1]
    assert ap.arm(force=True) == ACCEPTED


def test_fence_refuses_setpoints_and_holds():
    ap = make()
    t = airborne(ap)
    offboard(ap, t)
    outside = Setpoint(Goal(pos_xy=np.array([600.0, 200.0]), pos_z=20.0), t, "local", {"x": 1})
    assert not ap.offer_setpoint(outside, np.array([600.0, 200.0, 20.0]))
    assert ap.mode is Mode.HOLD and "Geofence" in ap.events[-1][1]
    high = Setpoint(Goal(pos_xy=np.array([200.0, 200.0]), pos_z=300.0), t, "local", {"x": 1})
    assert not ap.offer_setpoint(high, np.array([200.0, 200.0, 300.0]))
    assert "ceiling" in ap.events[-1][1]
    assert ap.takeoff(260.0, t) == DENIED


def test_fence_action_1_stays_offboard_but_holds_position():
    ap = make(fence_action=1)
    t = airborne(ap)
    offboard(ap, t)
    here = ap.pos.copy()
    outside = Setpoint(Goal(pos_xy=np.array([200.0, 900.0]), pos_z=20.0), t, "local", {"x": 1})
    assert not ap.offer_setpoint(outside, np.array([200.0, 900.0, 20.0]))
    run(ap, t, 0.5)
    assert ap.mode is Mode.OFFBOARD and np.linalg.norm(ap.pos - here) < 2.0


def test_velocity_setpoint_stops_at_the_fence():
    ap = make()
    t = airborne(ap)
    sp = Setpoint(Goal(vel_xy=np.array([0.0, 12.0]), pos_z=20.0), t, "local", {"x": 1})
    assert ap.offer_setpoint(sp, None) and ap.set_mode(Mode.OFFBOARD, t) == ACCEPTED
    for _ in range(400):
        t = run(ap, t, 0.1)
        if ap.mode is not Mode.OFFBOARD:
            break
        sp.received = t
    assert ap.mode is Mode.HOLD and ap.pos[1] <= 450.0
    assert any("Geofence" in text for _, text in ap.events)


def test_arming_rules():
    ap = make()
    assert ap.takeoff(10.0, 0.0) == DENIED  # disarmed
    t = airborne(ap)
    assert ap.disarm() == DENIED  # in the air
    assert ap.arm() == ACCEPTED  # already armed
    assert ap.disarm(force=True) == ACCEPTED and ap.pos[2] == 0.0
    assert t > 0


def test_a_vehicle_disarmed_standing_within_the_ground_band_settles_on_the_ground():
    """Landed is below GROUND_Z (5 cm), not at 0: once its motors stop, a vehicle disarmed at 4 cm stands on the
    ground -- the truth log says z = 0, as every test that checks "down and disarmed" expects."""
    from sim_vehicles.autopilot import GROUND_Z
    from sim_vehicles.kinematics import KinState

    ap = make()
    ap.armed = True
    ap.state = KinState.at(1.0, 2.0, 0.04, 0.0)
    assert 0.0 < ap.pos[2] < GROUND_Z and not ap.in_air
    assert ap.disarm() == ACCEPTED and ap.pos[2] == 0.0 and (ap.pos[0], ap.pos[1]) == (1.0, 2.0)
