"""Validation at the link boundary (gcs/fleet/inbound.py): every field the GCS reads, before anyone reads it."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.fleet.inbound import RULES, InboundCheck, problem
from gcs.fleet.state import Fleet
from vehicles.mavlink.link import open_dialect

pytestmark = pytest.mark.unit

D = open_dialect()


def _msg(m, sysid: int = 1):
    """A message as it comes off the wire (packed and decoded, so srcSystem and types are real)."""
    mav = D.MAVLink(None, srcSystem=sysid, srcComponent=1)
    buf = m.pack(mav)
    parser = D.MAVLink(None)
    return parser.parse_char(bytes(buf))


def _heartbeat():
    return _msg(D.MAVLink_heartbeat_message(2, 12, 128, 0, 4, 3))


def _gpi(lat=473977420, lon=85455940, alt=500000, rel=12000):
    return _msg(D.MAVLink_global_position_int_message(1000, lat, lon, alt, rel, 0, 0, 0, 0))


def _target(x=1.0, y=2.0, ident=0):
    return _msg(
        D.MAVLink_target_relative_message(
            0, ident, 2, x, y, 0.0, [1.0, 1.0, 1.0], 0.0, [1, 0, 0, 0], [1, 0, 0, 0], 0
        )
    )


def test_good_frames_pass():
    for m in (_heartbeat(), _gpi(), _target()):
        assert problem(m) is None


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 2e7])
def test_a_bad_detection_is_named_by_field_and_value(value):
    why = problem(_target(x=value))
    assert why is not None and why.startswith("x = ")


def test_out_of_range_latitude_is_refused():
    assert "lat" in problem(_gpi(lat=2_000_000_000))


@settings(max_examples=500, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True, width=32))
def test_whatever_float_a_detection_carries_only_finite_in_range_values_pass(x):
    ok = problem(_target(x=x)) is None
    assert ok == (math.isfinite(x) and abs(x) <= 1e7)


def test_fleet_drops_and_counts_bad_frames_and_keeps_the_last_good_state():
    fleet = Fleet()
    seen = []
    fleet.detection_handlers.append(lambda s, m: seen.append(m))
    fleet.feed(_heartbeat())
    fleet.feed(_gpi())
    fleet.feed(_gpi(lat=2_000_000_000))
    fleet.feed(_target(x=math.nan))
    fleet.feed(_target())
    v = fleet.vehicles[1]
    assert v.lat == pytest.approx(47.397742)
    assert len(seen) == 1  # only the good detection reached the handlers
    assert fleet.inbound.dropped == {"GLOBAL_POSITION_INT.lat": 1, "TARGET_RELATIVE.x": 1}


def test_every_rule_names_fields_of_its_message():
    for mtype, fields in RULES.items():
        cls = getattr(D, f"MAVLink_{mtype.lower()}_message")
        assert set(fields) <= set(cls.fieldnames), mtype


def test_the_check_counts_each_kind():
    c = InboundCheck()
    assert not c.accept(_target(x=math.nan)) and not c.accept(_target(x=math.inf))
    assert c.total == 2
