"""The way home the relief picks (gcs/mission/homing.py): down in its column when the column is clear, across
at its own layer first when another vehicle hovers under it -- a descent that waits on a vehicle below (itself
waiting to go home, maybe) would wait until its pack ran out, and its autopilot would then land it through the
one below."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from gcs.config_gcs import GcsConfig
from gcs.mission.relief import Relief

pytestmark = pytest.mark.unit


class Host:
    """What ``_depart`` asks of the mission: the vehicles, their positions, the record, a leg's timeout."""

    def __init__(self, positions: dict[int, tuple[float, float, float]]) -> None:
        self.positions = {s: np.array(p, dtype=float) for s, p in positions.items()}
        self.vehicles = [SimpleNamespace(sysid=s, state=SimpleNamespace(in_air=True)) for s in positions]
        self.records: list[tuple[str, dict]] = []

    def position(self, sysid: int) -> np.ndarray | None:
        return self.positions.get(sysid)

    def record(self, kind: str, **fields: object) -> None:
        self.records.append((kind, fields))

    def leg_timeout(self, sysid: int, a: np.ndarray, b: np.ndarray) -> float:
        return 60.0


def relief_for(host: Host) -> Relief:
    r = Relief(host, GcsConfig(), 3, None, 9.0, None, lambda: 1.0, lambda: 0.0)
    r.homes = {s: np.array([5.0 * s, 5.0, 0.0]) for s in host.positions}
    for s in host.positions:
        r.state[s] = "queued"
    return r


def test_a_clear_column_is_descended_first_then_crossed_at_the_return_altitude():
    host = Host({1: (45.0, 45.0, 60.0), 2: (135.0, 45.0, 40.0)})  # sysid 2 hovers far from 1's column
    r = relief_for(host)
    r._depart(host.vehicles[0])
    assert r.state[1] == "homing"
    kind, rec = host.records[-1]
    assert kind == "homing" and rec["first"] == "descend" and rec["below"] is None
    (_, turn), (_, pad) = r.paths[1]
    assert np.allclose(turn, [45.0, 45.0, 9.0]) and np.allclose(pad, [5.0, 5.0, 9.0])


def test_a_vehicle_under_it_sends_it_across_at_its_own_layer_first():
    host = Host({1: (45.0, 45.0, 60.0), 2: (45.8, 44.5, 40.0)})  # sysid 2 hovers in 1's column, lower
    r = relief_for(host)
    r._depart(host.vehicles[0])
    kind, rec = host.records[-1]
    assert kind == "homing" and rec["first"] == "across" and rec["below"] == 2
    (_, turn), (_, pad) = r.paths[1]
    assert np.allclose(turn, [5.0, 5.0, 60.0]) and np.allclose(pad, [5.0, 5.0, 9.0])
    assert r.homing[1].labels[1].name == "ACROSS"


def test_a_vehicle_above_it_or_below_the_return_altitude_is_not_in_its_way():
    host = Host({1: (45.0, 45.0, 60.0), 2: (45.0, 45.0, 80.0), 3: (45.5, 45.0, 2.0)})
    r = relief_for(host)
    r._depart(host.vehicles[0])
    assert host.records[-1][1]["first"] == "descend"
