"""The GCS's belief in a battery report against its voltage (gcs/fleet/battery.py), with ArduPilot's own numbers.

A percentage far *above* what the voltage says is not staked on (a wrong BATT_CAPACITY, a stuck gauge); one
far *below* it is the cautious reading and is believed -- which is what ArduCopter 4.0.7's SITL reports: its
voltage is SIM_BATT_VOLTAGE (12.6 V) less a load sag, 12.24 V in the hover whatever the mAh used (measured in
tests/sitl/test_sitl_battery_e2e.py), while its percentage counts the mAh down.
"""

from __future__ import annotations

import pytest

from gcs.fleet.battery import CONTRADICTION_S, Batteries, BatteryTrack

pytestmark = pytest.mark.unit


def test_arducopter_sitl_s_steady_voltage_does_not_unseat_its_falling_percentage():
    track = BatteryTrack(endurance_s=900.0)
    assert track.update(0.0, 1.0, 12.587, airborne=False).source == "reported"  # on the ground: 3 cells
    assert track.cells == 3
    for k in range(200):  # 200 s of hover, 100 % -> 40 %, the voltage steady
        view = track.update(1.0 + k, 1.0 - 0.003 * k, 12.242, airborne=True)
        assert view.source == "reported" and view.why is None, (k, view)
    assert view.drain_per_s == pytest.approx(0.003, rel=0.05)


def test_a_percentage_its_voltage_says_is_far_too_high_is_not_staked_on():
    track = BatteryTrack(endurance_s=900.0)
    track.update(0.0, 1.0, 16.8, airborne=False)  # 4S
    views = [track.update(1.0 + k, 0.8, 14.0, airborne=True) for k in range(int(CONTRADICTION_S) + 2)]
    assert views[0].source == "reported"  # for a moment: a sag in a climb is no lie
    assert views[-1].source == "estimate" and "contradicts" in views[-1].why


def test_a_drain_learnt_before_is_used_until_the_reports_teach_it_again():
    """A resumed GCS (or a vehicle on a swapped pack) has no reports yet: the drain it learnt before stands,
    not the configured endurance's much slower one, until enough new reports say otherwise."""
    first = Batteries(endurance_s=900.0, allow_estimate=True)
    for k in range(40):  # 40 s at 0.4 %/s: a 4-minute pack
        first.update(1, float(k), 1.0 - 0.004 * k, None, airborne=True)
    assert first.learnt()[1] == pytest.approx(0.004, rel=0.05)
    again = Batteries(endurance_s=900.0, allow_estimate=True)
    again.seed(first.learnt() | {2: float("nan"), 3: -1.0})  # nonsense is not seeded
    assert again.update(1, 100.0, 0.5, None, airborne=True).drain_per_s == pytest.approx(0.004, rel=0.05)
    assert again.update(2, 100.0, 0.5, None, airborne=True).drain_per_s == pytest.approx(1 / 900)
    assert again.update(3, 100.0, 0.5, None, airborne=True).drain_per_s == pytest.approx(1 / 900)
    for k in range(1, 30):  # the new reports, at half the rate, take over once there are enough
        view = again.update(1, 100.0 + k, 0.5 - 0.002 * k, None, airborne=True)
    assert view.drain_per_s == pytest.approx(0.002, rel=0.05)
