"""Local ENU/NED <-> WGS-84 through pymap3d, around the region's south-west corner."""

from __future__ import annotations

import numpy as np
import pytest

from vehicles import geodesy as g

pytestmark = pytest.mark.unit

ZURICH = g.Origin(47.397742, 8.545594, 488.0)


def test_enu_round_trip_is_exact():
    x, y, z = np.array([0.0, 4096.0, -300.0]), np.array([0.0, 4096.0, 1200.0]), np.array([0.0, 2048.0, 5.0])
    back = g.geodetic_to_enu(ZURICH, *g.enu_to_geodetic(ZURICH, x, y, z))
    assert np.allclose(back, (x, y, z), atol=1e-6)


def test_ned_is_enu_with_axes_swapped():
    lat1, lon1, alt1 = g.ned_to_geodetic(ZURICH, 100.0, 200.0, -30.0)
    lat2, lon2, alt2 = g.enu_to_geodetic(ZURICH, 200.0, 100.0, 30.0)
    assert (lat1, lon1, alt1) == pytest.approx((lat2, lon2, alt2), abs=1e-12)
    assert g.geodetic_to_ned(ZURICH, lat1, lon1, alt1) == pytest.approx((100.0, 200.0, -30.0), abs=1e-6)
    assert g.enu_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0) and g.ned_to_enu(2.0, 1.0, -3.0) == (1.0, 2.0, 3.0)


def test_directions_and_scale():
    lat, lon, _ = g.enu_to_geodetic(ZURICH, 0.0, 1000.0, 0.0)  # 1 km north
    assert lat > ZURICH.lat and lon == pytest.approx(ZURICH.lon, abs=1e-9)
    assert (lat - ZURICH.lat) * 111_200 == pytest.approx(1000.0, rel=5e-3)
    lat, lon, _ = g.enu_to_geodetic(ZURICH, 1000.0, 0.0, 0.0)  # 1 km east
    assert lon > ZURICH.lon


def test_local_frame_keeps_altitude_flat():
    """As in PX4: alt = origin.alt + up, so relative altitude equals local z far from the origin."""
    lat, lon, alt = g.local_to_global(ZURICH, 4000.0, 3000.0, 100.0)
    assert alt == 588.0
    exact = g.enu_to_geodetic(ZURICH, 4000.0, 3000.0, 100.0)[2]
    assert exact - alt > 1.0, "the ellipsoidal height differs by the curvature drop"
    assert g.global_to_local(ZURICH, lat, lon, alt) == pytest.approx((4000.0, 3000.0, 100.0), abs=1e-5)


def test_degE7():
    assert g.to_degE7(47.3977421) == 473977421
    assert g.from_degE7(473977421) == pytest.approx(47.3977421)
    assert list(g.to_degE7(np.array([1.0, -1.0]))) == [10_000_000, -10_000_000]


def test_invalid_origin_refused():
    with pytest.raises(ValueError, match="latitude"):
        g.Origin(95.0, 0.0, 0.0)
