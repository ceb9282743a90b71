"""ArduPilot's own flight code as the judge: the embedded default mission flown on ArduCopter SITL, unpatched.

Each test starts real ArduCopter processes (tests/sitl_harness.py: their own directories, free instance
numbers, every socket on 127.0.0.1) and ``gcs serve`` as a user types it, and checks the flight from
the vehicles' own reports in the GCS's tlog: armed, climbed, flew every step, landed and disarmed; the
fence read back on board; no autopilot process died (a NaN in a command aborts the SITL); never two
vehicles closer than ``separation_m``; no move declared stalled at the vehicles' own speeds; the GCS's
estimate of the vehicles' clock within 10 % of the SITL's measured speed; and no NaN ever sent.
"""

from __future__ import annotations

import pytest

from sitl_flight import fly
from sitl_harness import sitl, sitls

pytestmark = pytest.mark.sitl

SEPARATION_M = 3.0  # the embedded default's [gcs] separation_m
STEPS = 8  # the embedded default's [mission] steps


def check_flight(flight, steps: int = STEPS, legacy_fence: bool = False) -> None:
    assert flight.code == 0, flight.explain()
    for s in flight.sitls:
        assert s.alive, s.crashed()
        assert "Floating point exception" not in s.text()
    summary = flight.summary
    assert summary["steps"] == steps, summary
    assert summary["left_plan"] == {}, summary["left_plan"]  # nobody stalled, nobody taken over
    assert not [r for r in flight.records("left") if "stalled" in r["reason"]]
    for sysid, onboard in summary["onboard"].items():
        assert onboard["fence"] == "verified", onboard
        assert onboard["fence_protocol"].startswith("legacy" if legacy_fence else "mission"), onboard
    view = flight.tlog()
    for s in flight.sitls:
        assert view.armed_then_disarmed(s.sysid), f"sysid {s.sysid}: {view.armed[s.sysid][-3:]}"
        assert view.flew(s.sysid, 10.0), f"sysid {s.sysid} never climbed above 10 m"
        speed = view.speed(s.sysid)
        assert abs(summary["vehicle_clock"]["scale"] - speed) <= 0.1 * speed, (summary["vehicle_clock"], speed)
    assert view.min_separation() >= SEPARATION_M, view.min_separation()
    assert view.non_finite_sent() == []


def test_three_arducopter_4_0_7_fly_the_embedded_default_over_tcp(tmp_path):
    with sitls(3, "4.0.7", speedup=3) as fleet:
        flight = fly(tmp_path / "logs", fleet)
        check_flight(flight)


def test_three_arducopter_4_0_7_fly_it_behind_a_udp_forwarder(tmp_path):
    """ArduPilot's own set-up (sim_vehicle.py): a forwarder per vehicle between its TCP port and the GCS's UDP
    14550, speaking as sysid 255 component 230 itself -- not a vehicle, and warned about (it shares our sysid)."""
    with sitls(3, "4.0.7", speedup=5) as fleet:
        flight = fly(tmp_path / "logs", fleet, "--steps", "3", via="forwarder")
        check_flight(flight, steps=3)
        log = (flight.log_dir / "gcs.log").read_text()
        assert "another station speaks as sysid 255 (component 230" in log
        assert sorted(flight.summary["vehicles"]) == [1, 2, 3]


def test_one_arducopter_3_5_7_flies_it_with_the_legacy_fence_and_set_mode(tmp_path):
    with sitl("3.5.7", 1, speedup=5) as vehicle:
        flight = fly(tmp_path / "logs", [vehicle], "--vehicles", "1")
        check_flight(flight, legacy_fence=True)
        log = (flight.log_dir / "gcs.log").read_text()
        assert "DO_SET_MODE unsupported; the SET_MODE message instead" in log
        assert "FIRMWARE LIMIT, accepted" in log  # RTL on GCS loss, fixed 5 s: stated, accepted by the default
