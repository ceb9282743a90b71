"""The named vehicles of a mission (gcs.roster) and their config keys: pure, no sockets."""

from __future__ import annotations

import pytest

from gcs.config import load_config
from gcs.config_gcs import GcsConfig
from gcs.fleet.state import Event, Fleet, VehicleState
from gcs.roster import Roster, check_roster
from vehicles.core.config import ConfigError

pytestmark = pytest.mark.unit


def fleet_with(*states: VehicleState) -> Fleet:
    f = Fleet()
    for s in states:
        f.vehicles[s.sysid] = s
    return f


def test_open_roster_flies_any_vehicle_but_not_a_blocked_one():
    r = Roster()
    f = fleet_with(VehicleState(1), VehicleState(2), VehicleState(3))
    assert r.eligible(f, [1, 2, 3]) == [1, 2, 3]
    r.block(2, "two addresses")
    assert r.eligible(f, [1, 2, 3]) == [1, 3]
    assert r.summary()["blocked"] == {"2": "two addresses"}


def test_named_roster_watches_everyone_else():
    g = GcsConfig.model_validate({"vehicles": [{"sysid": 1}, {"sysid": 3, "uid": "0xabc"}]})
    r = Roster.from_config(g)
    f = fleet_with(VehicleState(1), VehicleState(2), VehicleState(3, uid=0xABC), VehicleState(9))
    assert r.eligible(f, [1, 2, 3, 9]) == [1, 3]
    assert r.summary()["watched"] == [2, 9]
    assert r.summary()["named"] == {"1": None, "3": "0xabc"}


def test_uid_must_be_reported_and_match():
    g = GcsConfig.model_validate({"vehicles": [{"sysid": 3, "uid": 2748}]})
    r = Roster.from_config(g)
    f = fleet_with(VehicleState(3))
    assert r.eligible(f, [3]) == [] and r.waiting_for_uid(f) == [3]  # not yet: ask for AUTOPILOT_VERSION
    f.vehicles[3].uid = 0xABC
    assert r.eligible(f, [3]) == [3]
    f.vehicles[3].uid = 0xDEF  # another device answers under this sysid
    r2 = Roster.from_config(g)
    assert r2.eligible(f, [3]) == [] and "0xdef" in r2.blocked[3]


def test_two_uids_for_one_sysid_block_it_until_an_operator_decides():
    r = Roster()
    v = VehicleState(5)
    r.on_fleet_event(Event.UID_CONFLICT, v)
    assert r.eligible(fleet_with(v), [5]) == []
    assert r.resolve(5) and not r.resolve(5)
    assert r.eligible(fleet_with(v), [5]) == [5]
    assert r.conflicts == 1


def test_link_conflict_message_names_both_addresses():
    r = Roster()
    r.on_link_conflict(7, ("127.0.0.1", 1000), ("127.0.0.1", 2000), False)
    assert r.blocked[7] == "two addresses: 127.0.0.1:2000 also speaks from 127.0.0.1:1000"


@pytest.mark.parametrize(
    "gcs, fragment",
    [
        ({"vehicles": [{"sysid": 1}, {"sysid": 1}]}, "sysid 1 named twice"),
        ({"vehicles": [{"sysid": 0}]}, "sysid"),
        ({"vehicles": [{"sysid": 1, "uid": "zz"}]}, "not an integer"),
        ({"vehicles": [{"sysid": 1, "uid": 0}]}, "0 means"),
        ({"vehicles": [{"sysid": 1, "name": "x"}]}, "name"),
        ({"signing": {"key_file": "k", "allow_unsigned": ["HEARTBEAT"]}}, "HEARTBEAT"),
        ({"signing": {"allow_unsigned": ["radio_status"]}}, "not a MAVLink message name"),
        ({"signing": {"key_file": "k"}, "adapter": "mavsdk"}, "mavsdk"),
    ],
)
def test_bad_roster_and_signing_config_is_refused_with_the_reason(tmp_path, gcs, fragment):
    lines = ["[gcs]"]
    for k, v in gcs.items():
        if k == "signing":
            continue
        lines.append(f"{k} = {_toml(v)}")
    if "signing" in gcs:
        lines.append("[gcs.signing]")
        lines += [f"{k} = {_toml(v)}" for k, v in gcs["signing"].items()]
    path = tmp_path / "c.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match=fragment):
        load_config(path)


def _toml(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + " }"
    return str(v)


def test_fewer_named_vehicles_than_mission_mavs_is_a_problem(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[mission]\nmavs = 3\n[gcs]\nvehicles = [{ sysid = 1 }, { sysid = 2 }]\n")
    assert check_roster(load_config(path)) == ["gcs.vehicles: 2 vehicle(s) named, but mission.mavs = 3"]
