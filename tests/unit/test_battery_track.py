"""The GCS's belief in a battery report against its voltage (vehicles/battery.py), with ArduPilot's own numbers.

A percentage far *above* what the voltage says is not staked on (a wrong BATT_CAPACITY, a stuck gauge); one
far *below* it is the cautious reading and is believed -- which is what ArduCopter 4.0.7's SITL reports: its
voltage is SIM_BATT_VOLTAGE (12.6 V) less a load sag, 12.24 V in the hover whatever the mAh used (measured in
tests/sitl/test_sitl_battery_e2e.py), while its percentage counts the mAh down.
"""

from __future__ import annotations

import pytest

from vehicles.battery import CONTRADICTION_S, BatteryTrack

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
