"""The two caches on the GCS's per-tick path give the answers they stand in for.

A vehicle's clock rate is recomputed at most once a second once it exists (``ClockSeries.rate_at``),
and the region frame serves repeated geodetic -> ENU conversions from a memo (``RegionFrame.to_enu``).
"""

from __future__ import annotations

import pytest

from gcs.fleet.frames import RegionFrame
from vehicles.clock import RATE_REFRESH_S, ClockSeries
from vehicles.geodesy import Origin, geodetic_to_enu

pytestmark = pytest.mark.unit


def _fill(s: ClockSeries, n: int, speed: float, t0: float = 0.0, b0: int = 1000) -> None:
    for i in range(n):
        s.samples.append((t0 + 0.2 * i, b0 + int(200 * speed * i)))


def test_a_first_rate_is_not_delayed_by_the_refresh_interval() -> None:
    s = ClockSeries()
    _fill(s, 5, 1.0)
    assert s.rate_at(1.0) is None  # not enough evidence yet
    _fill(s, 20, 1.0, t0=1.0, b0=2000)
    assert s.rate_at(1.01) == pytest.approx(1.0, rel=1e-3)  # 10 ms later: computed, not the cached None


def test_a_rate_is_refreshed_after_the_interval_and_not_before() -> None:
    s = ClockSeries()
    _fill(s, 30, 1.0)
    first = s.rate_at(10.0)
    assert first == pytest.approx(1.0, rel=1e-3)
    s.samples.clear()
    _fill(s, 30, 5.0)  # the vehicle now runs at x5
    assert s.rate_at(10.0 + RATE_REFRESH_S / 2) == first
    assert s.rate_at(10.0 + RATE_REFRESH_S) == pytest.approx(5.0, rel=1e-3) == s.rate()


def test_the_frame_memo_gives_pymap3d_s_answer_every_time() -> None:
    origin = Origin(47.0712, 15.4395, 353.0)
    frame = RegionFrame(origin)
    other = RegionFrame(Origin(-33.9, 151.2, 5.0))  # same lat/lon/alt keys, another origin: its own answer
    for lat, lon, alt in [(47.0713, 15.4397, 360.0), (47.0712, 15.4395, 353.0), (47.08, 15.45, 470.5)]:
        want = tuple(float(c) for c in geodetic_to_enu(origin, lat, lon, alt))
        assert frame.to_enu(lat, lon, alt) == want
        assert frame.to_enu(lat, lon, alt) == want  # served from the memo: the same numbers
        assert other.to_enu(lat, lon, alt) == tuple(
            float(c) for c in geodetic_to_enu(other.origin, lat, lon, alt)
        )
