"""Failsafe parameters: read, compared with the policy, fixed with read-back -- against real UDP peers.

The peers answer the parameter protocol as PX4 (integers bytewise in the float) and ArduPilot
(integers cast to float) do, keep their own values, and may refuse a PARAM_SET (answering with
the value still in force, as both autopilots do).
"""

from __future__ import annotations

import asyncio

import pytest
from mav_peer import Peer, closing_all, settle
from pymavlink.dialects.v20 import common as dialect

from gcs.onboard.failsafe_params import (
    INT32,
    REAL32,
    Policy,
    check,
    decode,
    encode,
    expected_params,
    format_table,
)
from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import Requester


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


class ParamVehicle:
    """A parameter server on a real socket: ``values`` name -> (value, MAV_PARAM_TYPE)."""

    def __init__(self, flavour, values, refuse=(), sysid=1, volts=None):
        self.flavour, self.values, self.refuse = flavour, dict(values), set(refuse)
        self.volts = (
            volts  # with a battery voltage (V; 65.535 = none): a SYS_STATUS after every answer, a stream
        )
        self.peer = Peer(sysid)
        self.sets: list[str] = []
        self.reads: list[tuple[str]] = []  # every name asked for

    def _value_msg(self, name):
        value, kind = self.values[name]
        return dialect.MAVLink_param_value_message(
            name.encode(),
            encode(self.flavour, kind, value),
            kind,
            len(self.values),
            list(self.values).index(name),
        )

    def _on(self, m, addr):
        t = m.get_type()
        if t not in ("PARAM_REQUEST_READ", "PARAM_SET"):
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
        name = name.split("\x00")[0]
        self.reads.append((name,))
        if name not in self.values:
            return  # both autopilots stay silent for an unknown parameter
        if t == "PARAM_SET":
            self.sets.append(name)
            if name not in self.refuse:
                kind = self.values[name][1]
                self.values[name] = (decode(self.flavour, kind, m.param_value), kind)
        self.peer.send(self._value_msg(name), addr)
        if self.volts is not None:
            self.peer.send(
                dialect.MAVLink_sys_status_message(
                    0, 0, 0, 0, round(self.volts * 1000), -1, 50, 0, 0, 0, 0, 0, 0
                ),
                addr,
            )

    async def open(self, link):
        await self.peer.open()
        self.peer.on_message = self._on
        self.peer.heartbeat(link.local_address)
        assert await settle(lambda: self.peer.sysid in link.peers, 10.0), "the GCS never heard the vehicle"
        return self


async def _link():
    link = MavLink(dialect, sysid=255)
    await link.open("127.0.0.1", 0)
    return link, Requester(link, timeout_s=0.3, retries=3)


POLICY = Policy(
    on_gcs_loss="land",
    gcs_loss_timeout_s=10.0,
    on_offboard_loss="hold",
    offboard_loss_timeout_s=1.0,
    on_fence_breach="hold",
)


# ArduCopter 4.x's battery parameters as SITL boots (BATT_CAPACITY 3300 mAh, failsafes off)
ARDU_BATTERY = {
    "BATT_CAPACITY": (3300.0, REAL32),
    "BATT_FS_LOW_ACT": (0.0, 2),
    "BATT_LOW_MAH": (0.0, REAL32),
    "BATT_FS_CRT_ACT": (0.0, 2),
    "BATT_CRT_MAH": (0.0, REAL32),
}


def px4_values(**over):
    base = {
        "COM_OF_LOSS_T": (1.0, REAL32),
        "COM_OBL_RC_ACT": (5.0, INT32),
        "COM_DL_LOSS_T": (10.0, INT32),
        "NAV_DLL_ACT": (3.0, INT32),
        "GF_ACTION": (2.0, INT32),
        "GF_MAX_VER_DIST": (120.0, REAL32),
        "BAT_LOW_THR": (0.15, REAL32),
        "BAT_CRIT_THR": (0.07, REAL32),
        "COM_LOW_BAT_ACT": (2.0, INT32),
    }
    base.update({k: (v, base[k][1]) for k, v in over.items()})
    return base


@pytest.mark.unit
def test_bytewise_and_cast_encodings_round_trip():
    for flavour in ("px4", "ardupilot"):
        for kind, value in ((INT32, 3.0), (INT32, -7.0), (REAL32, 1.5), (2, 5.0)):
            assert decode(flavour, kind, encode(flavour, kind, value)) == value
    assert encode("px4", INT32, 3.0) != 3.0 and encode("ardupilot", INT32, 3.0) == 3.0


@pytest.mark.unit
def test_the_policy_in_each_flavours_words():
    px4 = {e.name: e.value for e in expected_params("px4", POLICY, 120.0, 255)}
    assert px4 == {
        "COM_OF_LOSS_T": 1.0,
        "COM_OBL_RC_ACT": 5,
        "COM_DL_LOSS_T": 10,
        "NAV_DLL_ACT": 3,
        "GF_ACTION": 2,
        "GF_MAX_VER_DIST": 120.0,
        "BAT_LOW_THR": 0.15,
        "BAT_CRIT_THR": 0.07,
        "COM_LOW_BAT_ACT": 2,
    }
    ardu = {e.name: e.value for e in expected_params("ardupilot", POLICY, 120.0, 250)}
    assert ardu["SYSID_MYGCS"] == 250 and ardu["FS_GCS_ENABLE"] == 5 and ardu["FENCE_ALT_MAX"] == 120.0
    assert ardu["FENCE_ENABLE"] == 1 and ardu["FENCE_TYPE"] == 5 and ardu["GUID_TIMEOUT"] == 1.0
    assert "FENCE_RADIUS" not in ardu  # without the field's size, no circle is asked for


@pytest.mark.integration
def test_the_circle_fence_must_clear_the_whole_field():
    """ArduCopter refuses a guided destination outside its circle fence without a word (its dataflash log
    only: ERR NAVIGATION DEST_OUTSIDE_FENCE), and 4.0.7's 150 m default cuts a 360 m field: FENCE_RADIUS must
    be at least the field's diagonal -- a wider circle passes as it is."""
    (radius,) = [
        e
        for e in expected_params("ardupilot", POLICY, 120.0, 250, (4, 0, 7), circle_m=515.0)
        if e.name == "FENCE_RADIUS"
    ]
    assert radius.value == 515.0 and radius.at_least
    assert not radius.matches(150.0) and radius.matches(515.0) and radius.matches(1000.0)
    assert not radius.matches(float("nan"))


@pytest.mark.integration
def test_px4_as_configured_passes_without_a_single_set():
    async def body():
        link, req = await _link()
        veh = await ParamVehicle("px4", px4_values()).open(link)
        with closing_all(veh.peer, link):
            checks = await check(req, 1, expected_params("px4", POLICY, 120.0, 255), "px4", fix=True)
            assert all(c.ok and not c.fixed for c in checks) and veh.sets == []
            assert format_table(1, checks) == "sysid 1: failsafe parameters as configured"

    run(body())


@pytest.mark.integration
def test_differences_are_refused_with_a_table_or_fixed_and_read_back():
    async def body():
        link, req = await _link()
        veh = await ParamVehicle("px4", px4_values(NAV_DLL_ACT=0.0, COM_DL_LOSS_T=30.0)).open(link)
        with closing_all(veh.peer, link):
            exp = expected_params("px4", POLICY, 120.0, 255)
            refused = await check(req, 1, exp, "px4", fix=False)
            bad = {c.expected.name: c.actual for c in refused if not c.ok}
            assert bad == {"NAV_DLL_ACT": 0.0, "COM_DL_LOSS_T": 30.0} and veh.sets == []
            table = format_table(1, refused)
            assert "NAV_DLL_ACT" in table and "DIFFERS" in table and "GCS lost: land" in table
            fixed = await check(req, 1, exp, "px4", fix=True)
            assert all(c.ok for c in fixed) and {c.expected.name for c in fixed if c.fixed} == set(bad)
            assert veh.values["NAV_DLL_ACT"][0] == 3.0 and veh.values["COM_DL_LOSS_T"][0] == 10.0

    run(body())


@pytest.mark.integration
def test_a_refused_set_and_a_missing_parameter_stay_reported():
    async def body():
        link, req = await _link()
        values = {
            "FS_GCS_ENABLE": (0.0, 2),
            "FS_GCS_TIMEOUT": (5.0, REAL32),
            "SYSID_MYGCS": (255.0, 4),
            "FENCE_ENABLE": (0.0, 2),
            "FENCE_TYPE": (7.0, 2),
            "FENCE_ALT_MAX": (100.0, REAL32),
            "FENCE_ACTION": (1.0, 2),
            **ARDU_BATTERY,
        }  # no GUID_TIMEOUT
        veh = await ParamVehicle("ardupilot", values, refuse={"SYSID_MYGCS"}).open(link)
        with closing_all(veh.peer, link):
            exp = expected_params("ardupilot", POLICY, 120.0, 250)
            checks = await check(req, 1, exp, "ardupilot", fix=True, timeout_s=0.2)
            state = {c.expected.name: (c.ok, c.fixed, c.actual) for c in checks}
            assert state["SYSID_MYGCS"] == (False, False, 255.0)  # refused: the vehicle kept 255
            assert state["GUID_TIMEOUT"] == (False, False, None)
            assert state["FS_GCS_ENABLE"] == (True, True, 5.0) and state["FENCE_ALT_MAX"] == (
                True,
                True,
                120.0,
            )
            table = format_table(1, checks)
            assert "SYSID_MYGCS" in table and "MISSING" in table and "fixed" in table

    run(body())


@pytest.mark.unit
def test_a_bitmask_needs_its_bits_not_its_exact_value():
    fence_type = next(e for e in expected_params("ardupilot", POLICY, 120.0, 255) if e.name == "FENCE_TYPE")
    assert fence_type.matches(5.0) and fence_type.matches(7.0) and fence_type.matches(13.0)
    assert not fence_type.matches(4.0) and not fence_type.matches(3.0)


@pytest.mark.unit
def test_arducopter_before_4_1_has_no_timeouts_to_set_and_the_table_says_what_it_does_instead():
    """4.0.7 and 3.5.7 have no FS_GCS_TIMEOUT nor GUID_TIMEOUT (not even asked for: eight tries of silence each),
    and 3.5 no land on GCS loss and only RTL-or-land on a breach: the firmware's own behaviour is stated, and
    firmware_limits decides -- never an opaque MISSING that no setting can pass."""
    v40 = {e.name: e for e in expected_params("ardupilot", POLICY, 120.0, 255, (4, 0, 7))}
    assert not v40["FS_GCS_TIMEOUT"].present and "fixed 5 s" in v40["FS_GCS_TIMEOUT"].limit
    assert not v40["GUID_TIMEOUT"].present and v40["GUID_TIMEOUT"].limit is None  # hold: what 4.0 does anyway
    assert v40["FS_GCS_ENABLE"].value == 5 and v40["FS_GCS_ENABLE"].limit is None  # land exists in 4.0
    v35 = {e.name: e for e in expected_params("ardupilot", POLICY, 120.0, 255, (3, 5, 7))}
    assert v35["FS_GCS_ENABLE"].value == 1 and "RTL" in v35["FS_GCS_ENABLE"].limit
    assert v35["FENCE_ACTION"].value == 1 and v35["FENCE_ACTION"].limit
    v45 = {e.name: e for e in expected_params("ardupilot", POLICY, 120.0, 255, (4, 5, 7))}
    assert v45["FS_GCS_TIMEOUT"].present and v45["FS_GCS_TIMEOUT"].limit is None
    assert v45["GUID_TIMEOUT"].present and v45["GUID_TIMEOUT"].value == POLICY.offboard_loss_timeout_s
    land_after = Policy(on_offboard_loss="land")
    v40_land = {e.name: e for e in expected_params("ardupilot", land_after, 120.0, 255, (4, 0, 7))}
    assert "holds at the last one" in v40_land["GUID_TIMEOUT"].limit


@pytest.mark.integration
def test_a_firmware_limit_is_refused_by_default_and_flown_when_accepted():
    async def body():
        link, req = await _link()
        values = {
            "FS_GCS_ENABLE": (0.0, 2),
            "SYSID_MYGCS": (255.0, 4),
            "FENCE_ENABLE": (0.0, 2),
            "FENCE_TYPE": (7.0, 2),
            "FENCE_ALT_MAX": (100.0, REAL32),
            "FENCE_ACTION": (1.0, 2),
            **ARDU_BATTERY,
        }
        veh = await ParamVehicle("ardupilot", values).open(link)
        with closing_all(veh.peer, link):
            exp = expected_params("ardupilot", POLICY, 120.0, 255, (4, 0, 7))
            refused = await check(req, 1, exp, "ardupilot", fix=True, timeout_s=0.2)
            bad = [c.expected.name for c in refused if not c.ok]
            assert bad == ["FS_GCS_TIMEOUT"], (
                bad
            )  # the rest fixed; GUID_TIMEOUT's built-in hold is the policy
            assert "FIRMWARE LIMIT, refused" in format_table(1, refused)
            assert not any(s[0] in ("FS_GCS_TIMEOUT", "GUID_TIMEOUT") for s in veh.reads)  # never asked for
            accepted = await check(req, 1, exp, "ardupilot", fix=True, timeout_s=0.2, accept_limits=True)
            assert all(c.ok for c in accepted)
            assert "FIRMWARE LIMIT, accepted: ArduCopter 4.0.7 has no FS_GCS_TIMEOUT" in format_table(
                1, accepted
            )

    run(body())


@pytest.mark.integration
def test_the_low_battery_backstop_is_a_fraction_of_the_vehicles_own_capacity():
    """ArduCopter's low-battery failsafe counts remaining mAh: the policy's 15 % and 7 % become 495 and 231 mAh of
    SITL's 3300 mAh pack, set and read back -- under the GCS's own planned returns (battery_reserve)."""

    async def body():
        link, req = await _link()
        values = {
            "FS_GCS_ENABLE": (5.0, 2),
            "SYSID_MYGCS": (255.0, 4),
            "FENCE_ENABLE": (1.0, 2),
            "FENCE_TYPE": (7.0, 2),
            "FENCE_ALT_MAX": (120.0, REAL32),
            "FENCE_ACTION": (4.0, 2),
            **ARDU_BATTERY,
        }
        veh = await ParamVehicle("ardupilot", values).open(link)
        with closing_all(veh.peer, link):
            exp = expected_params("ardupilot", POLICY, 120.0, 255, (4, 0, 7))
            checks = {
                c.expected.name: c
                for c in await check(req, 1, exp, "ardupilot", fix=True, timeout_s=0.2, accept_limits=True)
            }
            assert checks["BATT_LOW_MAH"].actual == 495.0 and checks["BATT_CRT_MAH"].actual == 231.0
            assert checks["BATT_FS_LOW_ACT"].actual == 1.0 and checks["BATT_FS_CRT_ACT"].actual == 1.0  # land
            assert all(c.ok for c in checks.values())

    run(body())


@pytest.mark.integration
def test_the_low_voltage_backstop_is_set_per_cell_of_the_pack_the_vehicle_reports():
    """ArduCopter's BATT_LOW_VOLT default (10.5 V) is a 3S pack's 3.5 V a cell; once BATT_FS_LOW_ACT lands, it
    would land a 2S at once and never a 6S.  So both voltages are set per cell, the cells counted from the voltage
    the vehicle reports on the ground (SITL's 12.59 V: 3) at a full cell's 4.2 V -- never one more than it has, which
    would land it at once -- and only where it reports one (none: nothing to act on, not even asked for); 3.5 has
    the one threshold, FS_BATT_VOLTAGE."""

    async def body(volts, version, extra):
        link, req = await _link()
        values = {
            "FS_GCS_ENABLE": (5.0, 2),
            "SYSID_MYGCS": (255.0, 4),
            "FENCE_ENABLE": (1.0, 2),
            "FENCE_TYPE": (7.0, 2),
            "FENCE_ALT_MAX": (120.0, REAL32),
            "FENCE_ACTION": (4.0, 2),
            **extra,
        }
        veh = await ParamVehicle("ardupilot", values, volts=volts).open(link)
        with closing_all(veh.peer, link):
            exp = expected_params("ardupilot", POLICY, 120.0, 255, version)
            checks = {
                c.expected.name: c
                for c in await check(req, 1, exp, "ardupilot", fix=True, timeout_s=0.2, accept_limits=True)
            }
            assert all(c.ok for c in checks.values()), format_table(1, list(checks.values()))
            return checks, {r[0] for r in veh.reads}

    volts_40 = {"BATT_LOW_VOLT": (10.5, REAL32), "BATT_CRT_VOLT": (0.0, REAL32), **ARDU_BATTERY}
    for volts, low, critical in (
        (12.587, 10.5, 10.2),
        (8.3, 7.0, 6.8),
        (16.8, 14.0, 13.6),
        (24.9, 21.0, 20.4),
        (21.75, 17.5, 17.0),
    ):  # a full 5S LiHV: 5, never 6
        checks, _ = run(body(volts, (4, 0, 7), volts_40))
        assert checks["BATT_LOW_VOLT"].actual == pytest.approx(low), volts
        assert checks["BATT_CRT_VOLT"].actual == pytest.approx(critical), volts
        assert checks["BATT_LOW_VOLT"].fixed == (low != 10.5) and checks["BATT_CRT_VOLT"].fixed
    resumed = {**volts_40, "BATT_LOW_VOLT": (14.0, REAL32), "BATT_CRT_VOLT": (13.6, REAL32)}
    checks, _ = run(
        body(14.6, (4, 0, 7), resumed)
    )  # a 4S at 3.65 V a cell (in the air, --resume): 3 or 4 cells
    assert not checks["BATT_LOW_VOLT"].fixed and not checks["BATT_CRT_VOLT"].fixed  # the pre-flight's 4 kept
    checks, asked = run(body(65.535, (4, 0, 7), volts_40))  # no battery monitor: UINT16_MAX
    assert not checks["BATT_LOW_VOLT"].expected.present and not {"BATT_LOW_VOLT", "BATT_CRT_VOLT"} & asked
    v35 = {
        "BATT_CAPACITY": (3300.0, 6),
        "FS_BATT_ENABLE": (0.0, 2),
        "FS_BATT_MAH": (0.0, REAL32),
        "FS_BATT_VOLTAGE": (10.5, REAL32),
    }
    checks, asked = run(body(16.8, (3, 5, 7), v35))
    assert checks["FS_BATT_VOLTAGE"].actual == pytest.approx(14.0) and checks["FS_BATT_ENABLE"].actual == 1.0
    assert not {"BATT_LOW_VOLT", "BATT_CRT_VOLT", "BATT_FS_LOW_ACT"} & asked
