"""What a vehicle we did not write may send, and what it must not change, on a virtual clock.

Messages are real MAVLink 2 packets packed by pymavlink's codec and decoded again; the Fleet is fed
them directly with an injected clock, so the timing is exact and nothing sleeps.
"""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import common as dialect

from gcs.fleet.adapters.takeoff_guard import ClimbLimits, TakeoffGuard, overshoot
from gcs.fleet.state import Event, Fleet, VehicleState, choose_flavour
from vehicles.clock import VehicleClock, agreeing_group

pytestmark = pytest.mark.unit


class Sender:
    """One (sysid, compid) that packs messages as a real autopilot would, sequence numbers included."""

    def __init__(self, sysid: int, compid: int = 1) -> None:
        self.mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = dialect.MAVLink(None)

    def wire(self, msg: Any) -> Any:
        data = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        (out,) = self.parser.parse_buffer(data)
        return out

    def heartbeat(
        self,
        autopilot: int = 12,
        base_mode: int = 1,
        custom_mode: int = 0,
        status: int = 3,
        mav_type: int = 2,
    ) -> Any:
        return self.wire(
            dialect.MAVLink_heartbeat_message(mav_type, autopilot, base_mode, custom_mode, status, 3)
        )

    def position(self, boot_ms: int, rel_mm: int = 0) -> Any:
        return self.wire(
            dialect.MAVLink_global_position_int_message(
                boot_ms, 473977420, 85455940, 488000 + rel_mm, rel_mm, 0, 0, 0, 0
            )
        )

    def system_time(self, boot_ms: int) -> Any:
        return self.wire(dialect.MAVLink_system_time_message(1_700_000_000_000_000, boot_ms))


class World:
    """A fleet on a virtual clock."""

    def __init__(self) -> None:
        self.now = 100.0
        self.events: list[tuple[Event, int]] = []
        self.clock = VehicleClock(clock=lambda: self.now)
        self.fleet = Fleet(
            link_timeout_s=3.0,
            clock=lambda: self.now,
            vehicle_clock=self.clock,
            on_event=lambda e, v: self.events.append((e, v.sysid)),
        )

    def fly(
        self,
        senders: dict[Sender, float],
        seconds: float,
        hz: float = 10.0,
        boot0: int = 5_000,
        extra: Any = None,
    ) -> None:
        """Each sender streams HEARTBEAT (1 Hz vehicle) and GLOBAL_POSITION_INT at ``hz`` for ``seconds`` wall s,
        its clock running at the rate given; ``extra(sender, boot_ms)`` may add messages."""
        t0 = self.now
        steps = int(seconds * hz)
        for i in range(steps):
            self.now = t0 + i / hz
            for s, rate in senders.items():
                boot = boot0 + int((self.now - t0 + getattr(s, "offset", 0.0)) * rate * 1000)
                if i % int(hz) == 0:
                    self.fleet.feed(s.heartbeat())
                self.fleet.feed(s.position(boot))
                if extra is not None:
                    for m in extra(s, boot):
                        self.fleet.feed(m)
        self.now = t0 + steps / hz


def test_clock_is_one_until_sustained_evidence_then_the_true_speed():
    w = World()
    a, b = Sender(1), Sender(2)
    w.fly({a: 5.0, b: 5.0}, seconds=1.0)
    assert not w.clock.known and w.clock.scale == 1.0  # one wall second is not yet sustained
    w.fly({a: 5.0, b: 5.0}, seconds=3.0, boot0=10_000)
    assert w.clock.known and abs(w.clock.scale - 5.0) < 0.05


def test_zero_system_time_stamps_and_a_second_component_change_nothing():
    w = World()
    ap, camera = Sender(1, 1), Sender(1, 100)

    def noise(s: Sender, boot: int) -> list[Any]:
        # MAVSDK's TelemetryServer.publish_unix_epoch_time: SYSTEM_TIME with time_boot_ms = 0, and a
        # camera that heartbeats as armed in another mode and stamps its own (fast) position messages.
        return [
            s.system_time(0),
            camera.heartbeat(autopilot=8, base_mode=128, custom_mode=6 << 16, mav_type=30),
            camera.position(boot * 21),
        ]

    w.fly({ap: 1.0}, seconds=4.0, extra=noise)
    v = w.fleet.vehicles[1]
    assert w.clock.known and abs(w.clock.scale - 1.0) < 0.02
    assert v.reboots == 0 and [e for e, _ in w.events] == [Event.DISCOVERED]
    assert not v.armed and v.custom_mode == 0  # only the autopilot's HEARTBEAT sets mode and armed
    assert v.autopilot_compid == 1 and set(v.components) == {1, 100} and v.components[100].type == 30
    assert v.ignored_from_components > 0 and v.seq_lost == 0  # sequence numbers are per component


def test_a_companion_heartbeat_does_not_keep_a_silent_autopilot_alive():
    w = World()
    ap, companion = Sender(1, 1), Sender(1, 191)
    w.fly({ap: 1.0}, seconds=2.0)
    for _ in range(40):  # the autopilot falls silent; the companion computer keeps heartbeating
        w.now += 0.1
        w.fleet.feed(companion.heartbeat(autopilot=8, mav_type=18))
        w.fleet.watchdog()
    assert (Event.LOST, 1) in w.events


def test_a_rogue_sysid_with_a_50x_clock_changes_nobodys_timeouts():
    w = World()
    fleet = {Sender(1): 1.0, Sender(2): 1.0, Sender(3): 1.0}
    rogue = Sender(77)
    w.fly({**fleet, rogue: 50.0}, seconds=4.0)
    assert w.clock.known and abs(w.clock.scale - 1.0) < 0.02  # the majority agrees; 77 is ignored
    w.clock.follow([1, 2, 3])  # and once the mission flies 1-3, only they count at all
    w.now += 0.5
    assert abs(w.clock.scale - 1.0) < 0.02 and set(w.clock.rates()) == {1, 2, 3}


def test_no_majority_keeps_the_clock_unknown_at_one():
    w = World()
    w.fly({Sender(1): 1.0, Sender(2): 50.0}, seconds=4.0)
    assert not w.clock.known and w.clock.scale == 1.0


def test_outlier_stamps_and_backsteps_are_refused_and_counted():
    now = [0.0]
    c = VehicleClock(clock=lambda: now[0])
    assert c.observe(1, 1000)
    now[0] = 0.1
    assert not c.observe(1, 1000 + 3_600_000)  # an hour in a tenth of a second
    assert not c.observe(1, 900)  # backwards
    assert not c.observe(1, 0)  # zero
    r = c.report()["refused"]["1"]
    assert r == {"zero": 1, "backwards": 1, "outliers": 1}


def test_one_backstep_without_evidence_is_not_a_reboot_but_a_silence_makes_it_one():
    w = World()
    ap = Sender(1)
    w.fly({ap: 1.0}, seconds=3.0, boot0=60_000)
    w.fleet.feed(ap.position(1_000))  # one stray stamp from the past
    w.now += 0.1
    w.fly({ap: 1.0}, seconds=1.0, boot0=63_100)
    v = w.fleet.vehicles[1]
    assert v.reboots == 0 and v.time_boot_ms > 63_000
    w.now += 2.0  # silence: the autopilot restarts
    w.fly({ap: 1.0}, seconds=0.5, boot0=800)
    assert v.reboots == 1 and (Event.REBOOTED, 1) in w.events and v.time_boot_ms < 2_000


def test_boot_status_confirms_a_reboot_without_a_silence():
    w = World()
    ap = Sender(1)
    w.fly({ap: 1.0}, seconds=3.0, boot0=60_000)
    w.fleet.feed(ap.heartbeat(status=1))  # MAV_STATE_BOOT
    w.fleet.feed(ap.position(500))
    assert w.fleet.vehicles[1].reboots == 1


def test_vehicle_clock_pin_is_validated():
    assert VehicleClock(fixed=1.0).known and VehicleClock(fixed=1.0).scale == 1.0
    with pytest.raises(ValueError, match="vehicle_clock = 0.0"):
        VehicleClock(fixed=0.0)


def test_agreeing_group_prefers_the_majority():
    assert agreeing_group({1: 1.0, 2: 1.05, 3: 50.0}) == [1, 2]
    assert agreeing_group({1: 5.0, 2: 5.2, 3: 4.9, 4: 1.0}) == [1, 2, 3]


def test_auto_flavour_says_what_and_why():
    v = VehicleState(sysid=1, autopilot=3)
    assert choose_flavour(v) == ("ardupilot", "HEARTBEAT.autopilot = ARDUPILOTMEGA, no AUTOPILOT_VERSION")
    v = VehicleState(sysid=1, autopilot=0, uid=5, capabilities=8, flight_sw_version=(4 << 24) | (1 << 16))
    name, why = choose_flavour(v)
    assert name == "generic" and "GENERIC" in why and "COMMAND_INT yes" in why and "4.1.0" in why
    assert choose_flavour(VehicleState(sysid=1, autopilot=0, flavour_setting="px4")) == ("px4", "configured")


def test_takeoff_guard_trips_once_past_the_altitude_plus_margin_or_the_ceiling():
    lim = ClimbLimits(target_m=10.0, margin_m=5.0, ceiling_m=120.0)
    s = VehicleState(sysid=1, relative_alt=14.9)
    assert overshoot(s, lim) is None
    s.relative_alt = 15.2
    assert "past its take-off altitude" in overshoot(s, lim)
    assert "above the ceiling" in overshoot(
        VehicleState(sysid=2, relative_alt=121.0), ClimbLimits(118.0, 5.0, 120.0)
    )
    guard = TakeoffGuard({1: lim})
    assert guard.check({1: s}) == [1] and guard.check({1: s}) == []  # reported once


def test_home_altitude_that_contradicts_global_position_is_corrected():
    w = World()
    ap = Sender(1)
    w.fly({ap: 1.0}, seconds=0.5)
    # MAVSDK 4.1 TelemetryServer.publish_home: HOME_POSITION.altitude carries the relative altitude (0 m)
    w.fleet.feed(
        ap.wire(dialect.MAVLink_home_position_message(473977420, 85455940, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))
    )
    v = w.fleet.vehicles[1]
    assert v.home is None  # judged by the next position, not by one from before it
    w.fly({ap: 1.0}, seconds=0.2)
    assert v.home is not None and abs(v.home[2] - 488.0) < 0.01 and v.home_alt_corrected == 1


def test_home_is_judged_by_a_position_from_after_it_not_by_one_from_before_home_was_set():
    """ArduCopter 3.5 reports relative_alt = alt until its home is set, then HOME_POSITION: the position before
    it says home is at 0 m AMSL, the one after agrees with HOME_POSITION -- no correction, no error."""
    w = World()
    ap = Sender(1)
    w.fleet.feed(ap.heartbeat(autopilot=3))
    w.fleet.feed(
        ap.wire(
            dialect.MAVLink_global_position_int_message(5000, 473977420, 85455940, 488000, 488000, 0, 0, 0, 0)
        )
    )
    w.fleet.feed(
        ap.wire(
            dialect.MAVLink_home_position_message(473977420, 85455940, 488000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        )
    )
    w.fleet.feed(ap.position(5100))
    v = w.fleet.vehicles[1]
    assert v.home == (47.397742, 8.545594, 488.0) and v.home_alt_corrected == 0


def test_arducopters_zeros_before_its_ekf_origin_are_no_position():
    """ArduCopter 4.0 sends GLOBAL_POSITION_INT with lat = lon = 0, then with its GPS's lat/lon but alt = 0 and
    relative_alt = 0, until its EKF has an origin: neither is where the vehicle is."""
    w = World()
    ap = Sender(1)
    w.fleet.feed(ap.heartbeat(autopilot=3))
    w.fleet.feed(ap.wire(dialect.MAVLink_global_position_int_message(2586, 0, 0, 0, 0, 0, 0, 0, 0)))
    w.fleet.feed(
        ap.wire(dialect.MAVLink_global_position_int_message(3086, 473993606, 85479825, 0, 0, 0, 0, 0, 0))
    )
    v = w.fleet.vehicles[1]
    assert v.lat is None and v.alt_amsl is None
    w.fleet.feed(ap.position(3586))
    assert v.lat == pytest.approx(47.397742) and v.alt_amsl == 488.0


def test_a_rogue_heard_alone_first_sets_nothing_for_the_vehicles_the_mission_will_fly():
    w = World()
    rogue, fleet = Sender(77), {Sender(1): 5.0, Sender(2): 5.0, Sender(3): 5.0}
    w.fly({rogue: 50.0}, seconds=3.0)
    assert w.clock.scale == pytest.approx(50.0, rel=0.05)  # alone, it is everyone's clock
    w.clock.follow([1, 2, 3])  # what the mission does before it waits for the clock
    assert not w.clock.known and w.clock.scale == 1.0
    w.fly({rogue: 50.0, **fleet}, seconds=3.0, boot0=200_000)
    assert w.clock.known and w.clock.scale == pytest.approx(5.0, rel=0.02)
