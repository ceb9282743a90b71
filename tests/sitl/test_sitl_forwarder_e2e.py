"""ArduPilot's own set-up (sim_vehicle.py): three ArduCopter 4.0.7 behind a UDP forwarder per vehicle.

The forwarder speaks as sysid 255 component 230 itself, as MAVProxy does: not a vehicle, and warned
about, since it shares the GCS's sysid (its heartbeats keep the vehicles' GCS failsafe alive).
"""

from __future__ import annotations

import pytest
from sitl_flight import check_flight, fly
from sitl_harness import sitls

pytestmark = pytest.mark.sitl


def test_three_arducopter_4_0_7_fly_it_behind_a_udp_forwarder(tmp_path):
    with sitls(3, "4.0.7", speedup=5) as fleet:
        flight = fly(tmp_path / "logs", fleet, "--steps", "3", via="forwarder")
        check_flight(flight, steps=3)
        log = (flight.log_dir / "gcs.log").read_text()
        assert "another station speaks as sysid 255 (component 230" in log
        assert sorted(flight.summary["vehicles"]) == [1, 2, 3]
