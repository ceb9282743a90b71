"""ArduPilot's own flight code as the judge: the embedded default mission on three ArduCopter 4.0.7 SITL, over TCP.

Each test of the sitl layer starts real ArduCopter processes (tests/support/sitl_harness.py: their own
directories, free instance numbers, every socket on 127.0.0.1) and ``gcs serve`` as a user types it,
and checks the flight from the vehicles' own reports in the GCS's tlog (sitl_flight.check_flight):
armed, climbed, flew every step, landed and disarmed; the fence read back on board; no autopilot
process died (a NaN in a command aborts the SITL); never two vehicles closer than ``separation_m``;
no move declared stalled at the vehicles' own speeds; the estimate of the vehicles' clock within
10 % of the SITL's measured speed; and no NaN ever sent.
"""

from __future__ import annotations

import pytest
from sitl_flight import check_flight, fly
from sitl_harness import sitls

pytestmark = pytest.mark.sitl


def test_three_arducopter_4_0_7_fly_the_embedded_default_over_tcp(tmp_path):
    with sitls(3, "4.0.7", speedup=5) as fleet:
        check_flight(fly(tmp_path / "logs", fleet))
