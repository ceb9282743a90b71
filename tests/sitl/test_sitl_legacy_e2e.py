"""ArduCopter 3.5.7: no fence missions (the legacy FENCE_POINT protocol), no DO_SET_MODE (SET_MODE), no
REQUEST_MESSAGE (520), no SET_MESSAGE_INTERVAL (REQUEST_DATA_STREAM), no EXTENDED_SYS_STATE (landed from
its HEARTBEAT), no land on GCS loss -- and the embedded default flies it, stating each firmware limit.
"""

from __future__ import annotations

import pytest
from sitl_flight import check_flight, fly
from sitl_harness import sitl

pytestmark = pytest.mark.sitl


def test_one_arducopter_3_5_7_flies_it_with_the_legacy_fence_and_set_mode(tmp_path):
    with sitl("3.5.7", 1, speedup=5) as vehicle:
        flight = fly(tmp_path / "logs", [vehicle], "--vehicles", "1")
        check_flight(flight, legacy_fence=True)
        log = (flight.log_dir / "gcs.log").read_text()
        assert "DO_SET_MODE unsupported; the SET_MODE message instead" in log
        assert (
            "FIRMWARE LIMIT, accepted" in log
        )  # RTL on GCS loss, fixed 5 s: stated, accepted by the default
