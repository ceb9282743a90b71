"""What the emulated autopilot does on its own: COM_OBL_RC_ACT after offboard loss, GF_ACTION on a breach,
an uploaded fence polygon in place of the configured rectangle (simulated time, no sockets)."""

from __future__ import annotations

import numpy as np
import pytest
from autopilot_harness import make_autopilot, run

from sim_vehicles.autopilot import ACCEPTED, Autopilot, Setpoint
from sim_vehicles.kinematics import Goal
from sim_vehicles.px4 import Mode
from vehicles.protocols.fence import Polygon

pytestmark = pytest.mark.unit


def make(**emu) -> Autopilot:
    return make_autopilot(250.0, **emu)


def offboard_at(ap: Autopilot, goal=(220.0, 210.0, 20.0)) -> float:
    assert ap.arm() == ACCEPTED and ap.takeoff(20.0, 0.0) == ACCEPTED
    t = run(ap, 0.0, 30.0, until=lambda a: a.mode is Mode.HOLD)
    sp = Setpoint(Goal(pos_xy=np.array(goal[:2]), pos_z=goal[2]), t, "local", {"x": 1})
    assert ap.offer_setpoint(sp, np.array(goal)) and ap.set_mode(Mode.OFFBOARD, t) == ACCEPTED
    return t


@pytest.mark.parametrize("action,mode", [(3, Mode.RTL), (4, Mode.LAND), (5, Mode.HOLD)])
def test_offboard_loss_runs_com_obl_rc_act(action, mode):
    ap = make(offboard_loss_timeout=1.0, offboard_loss_action=action)
    t = offboard_at(ap)
    run(ap, t, 3.0, until=lambda a: a.mode is not Mode.OFFBOARD)
    assert ap.mode is mode


@pytest.mark.parametrize("action,mode", [(2, Mode.HOLD), (3, Mode.RTL), (5, Mode.LAND)])
def test_a_setpoint_out_of_the_fence_runs_gf_action(action, mode):
    ap = make(fence_action=action, offboard_loss_timeout=30.0)
    t = offboard_at(ap)
    out = np.array([600.0, 200.0, 20.0])
    assert not ap.offer_setpoint(Setpoint(Goal(pos_xy=out[:2], pos_z=20.0), t, "local", {}), out)
    assert ap.mode is mode


def test_an_uploaded_polygon_replaces_the_configured_rectangle():
    ap = make()
    home = ap.home
    inside_rect_outside_poly = np.array([-20.0, 200.0, 10.0])
    assert ap.current_fence().violation(inside_rect_outside_poly, home) is None
    # (north, east) vertices of a 400 m square from the origin
    ap.fence_polygons = (Polygon(((0.0, 0.0), (0.0, 400.0), (400.0, 400.0), (400.0, 0.0))),)
    assert "outside fence" in ap.current_fence().violation(inside_rect_outside_poly, home)
    assert ap.current_fence().violation(np.array([20.0, 200.0, 10.0]), home) is None
    assert "above ceiling" in ap.current_fence().violation(np.array([20.0, 200.0, 300.0]), home)


def test_a_data_link_failsafe_cannot_be_undone_by_a_mode_change_until_a_gcs_is_heard():
    ap = make(datalink_loss_timeout=5, datalink_loss_action=3, offboard_loss_timeout=30.0)
    ap.gcs_heartbeat(0.0)
    t = offboard_at(ap, goal=(220.0, 210.0, 40.0))
    t = run(ap, t, 10.0, until=lambda a: a.mode is Mode.LAND)
    assert ap.mode is Mode.LAND
    assert ap.set_mode(Mode.OFFBOARD, t) != ACCEPTED and ap.set_mode(Mode.HOLD, t) != ACCEPTED
    assert ap.mode is Mode.LAND and any("mode change denied" in text for _, text in ap.events)
    ap.gcs_heartbeat(t)  # a GCS is back (e.g. gcs serve --resume): it may take the vehicle again
    assert ap.set_mode(Mode.HOLD, t) == ACCEPTED


def test_setpoints_refused_outside_offboard_do_not_make_a_stream():
    ap = make(offboard_loss_timeout=30.0)
    assert ap.arm() == ACCEPTED and ap.takeoff(20.0, 0.0) == ACCEPTED
    t = run(ap, 0.0, 30.0, until=lambda a: a.mode is Mode.HOLD)
    out = np.array([600.0, 200.0, 20.0])
    for _ in range(5):
        assert not ap.offer_setpoint(Setpoint(Goal(pos_xy=out[:2], pos_z=20.0), t, "local", {}), out)
    assert ap.set_mode(Mode.OFFBOARD, t) != ACCEPTED and ap.mode is Mode.HOLD
