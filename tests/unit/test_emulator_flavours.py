"""The emulator's dialects of behaviour (``--autopilot px4|ardupilot|generic``) on simulated time, no sockets."""

from __future__ import annotations

import numpy as np
import pytest
from autopilot_harness import DT, make_autopilot, run

from sim_vehicles.autopilot import ACCEPTED, DENIED, Autopilot, Setpoint
from sim_vehicles.flavours import (
    AC_GUIDED,
    AC_LAND,
    AC_LOITER,
    ARDUPILOT,
    FLAVOURS,
    GENERIC,
    PX4,
    EmulatedFlavour,
)
from sim_vehicles.kinematics import Goal
from sim_vehicles.px4 import Mode

pytestmark = pytest.mark.unit


def make(flavour: EmulatedFlavour, **emu) -> Autopilot:
    return make_autopilot(120.0, flavour, **emu)


def test_ardupilot_takes_off_only_in_guided_and_stays_guided():
    ap = make(ARDUPILOT)
    assert ap.arm() == ACCEPTED
    assert ap.takeoff(10.0, 0.0) == DENIED and "not in GUIDED" in ap.events[-1][1]
    assert ap.set_mode(Mode.OFFBOARD, 0.0) == ACCEPTED  # GUIDED needs no setpoint stream
    assert ap.takeoff(10.0, 0.0) == ACCEPTED
    assert ARDUPILOT.custom_mode(ap.mode) == AC_GUIDED  # climbing, still GUIDED on the wire
    run(ap, 0.0, 20.0, until=lambda a: a.mode is not Mode.TAKEOFF)
    assert ap.mode is Mode.OFFBOARD and ap.pos[2] == pytest.approx(10.0, abs=0.3)
    assert ARDUPILOT.decode(AC_LAND) is Mode.LAND and ARDUPILOT.decode(AC_LOITER) is Mode.HOLD


def test_ardupilot_position_targets_do_not_time_out_velocity_targets_do():
    ap = make(ARDUPILOT)
    ap.arm(), ap.set_mode(Mode.OFFBOARD, 0.0), ap.takeoff(10.0, 0.0)
    t = run(ap, 0.0, 20.0, until=lambda a: a.mode is not Mode.TAKEOFF)
    ap.offer_setpoint(Setpoint(Goal(pos_xy=np.array([230.0, 200.0]), pos_z=10.0), t, "local", {}), None)
    t = run(ap, t, 30.0)  # no renewal for far longer than GUID_TIMEOUT
    assert ap.mode is Mode.OFFBOARD and ap.pos[0] == pytest.approx(230.0, abs=0.5)
    ap.offer_setpoint(Setpoint(Goal(vel_xy=np.array([2.0, 0.0]), vel_z=0.0), t, "local", {}), None)
    run(ap, t, 10.0)
    assert ap.mode is Mode.OFFBOARD and ap.setpoint is None and np.linalg.norm(ap.state.vel) < 0.5


def test_ardupilot_gcs_failsafe_counts_only_sysid_mygcs():
    ap = make(ARDUPILOT, datalink_loss_action=2, datalink_loss_timeout=5)
    assert ap.params["FS_GCS_ENABLE"] == 1 and ap.params["FS_GCS_TIMEOUT"] == 5.0  # RTL after 5 s
    ap.arm(), ap.set_mode(Mode.OFFBOARD, 0.0), ap.takeoff(10.0, 0.0)
    ap.gcs_heartbeat(0.0, 255)
    for k in range(1, 200):  # another ground station (sysid 200) keeps heartbeating: it does not count
        ap.gcs_heartbeat(k * DT, 200)
        ap.tick(k * DT, DT)
    assert ap.mode is Mode.RTL and ap.datalink_lost


def test_generic_reads_no_ceiling_into_its_takeoff():
    ap = make(GENERIC)
    ap.arm()
    assert ap.takeoff(498.0, 0.0) == ACCEPTED  # the naive stack the GCS's take-off guard is for
    px = make(PX4)
    px.arm()
    assert px.takeoff(498.0, 0.0) == DENIED


def test_flavours_announce_themselves():
    assert {f: FLAVOURS[f].autopilot for f in FLAVOURS} == {"px4": 12, "ardupilot": 3, "generic": 0}
    assert GENERIC.system_time_boot_zero and not PX4.system_time_boot_zero
    names = {p.name for p in ARDUPILOT.params}
    assert {"FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "GUID_TIMEOUT", "SYSID_MYGCS"} <= names
    assert "COM_OF_LOSS_T" not in names and "NAV_DLL_ACT" not in names
