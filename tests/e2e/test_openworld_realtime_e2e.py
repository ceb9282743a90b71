"""End to end, in real time: autopilots we did not write, at the speed of the real thing.

Split from test_openworld_e2e.py because this flight is the longest of that family (real time, about a
minute and a half): in a file of its own it runs beside the others, not after them.  Three vehicles built
on MAVSDK's server plugins (TelemetryServer, ActionServer, ParamServer), which send what MAVSDK sends:
zero SYSTEM_TIME stamps, COMMAND_INT take-off in a relative frame, a home at 0 m.  (The generic flavour
also flies at x5 in test_openworld_e2e.py; the vehicle clock at x1 is checked here and on ArduPilot's
own SITL in tests/sitl/test_sitl_faults_e2e.py.)
"""

from __future__ import annotations

import re

import pytest
from openworld_harness import assert_clean_flight, fly_mavsdk

pytestmark = pytest.mark.e2e


def test_three_mavsdk_server_vehicles(tmp_path):
    f = fly_mavsdk(tmp_path, 1)
    assert_clean_flight(f, 1.0)
    # the steps flown, nobody sent home: its battery reads 90 % (MAVSDK's Battery takes a fraction)
    assert f.summary["steps"] == 1 and f.summary["left_plan"] == {}, f.summary
    log = f.gcs_log
    # its AUTOPILOT_VERSION declares no COMMAND_INT (MAVSDK's server plugins answer none): honoured, the take-off
    # goes as COMMAND_LONG with the altitude above home at once (a COMMAND_INT would go unanswered)
    assert "flavour generic" in log and "COMMAND_INT no" in log
    assert (
        re.search(r"NAV_TAKEOFF param7 = [\d.]+ m \(above home\)", log)
        and "COMMAND_INT, relative frame" not in log
    )
    assert "HOME_POSITION.altitude 0.0 m disagrees" in log  # MAVSDK's publish_home gap, caught by the GCS
    refused = f.summary["vehicle_clock"]["refused"]  # SYSTEM_TIME's zero stamps never reached the clock
    assert all(r["zero"] == 0 for r in refused.values()), refused
