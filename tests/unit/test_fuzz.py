"""Hostile input, fuzzed in process: the GCS link and its handlers, and the emulator's link and vehicle.

Structure-aware datagrams (``tests/support/mav_fuzz.py``: valid frames of every message with extreme
fields, unknown ids, lies, truncation, garbage) plus the committed corpus
(``tests/support/fuzz_corpus/``), driven by Hypothesis and by a fixed-seed volume run.  No sockets: the
datagrams enter where the socket would hand them over (``MavLink.on_datagram``,
``VehicleLink.datagram_received``), so each example is fast and every handler is reached.
The e2e version (a GCS flying a mission under fire) is ``test_fuzz_e2e.py``; the long run is
``bench/bench_fuzz.py``.

Asserted: nothing raises, no handler fails, and every table a peer can grow stays within its
limit (parsers per address, unknown ids logged, events, vehicles, log lines).
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from mav_fuzz import Fuzzer, hypothesis_datagrams, load_corpus, source_sysid

from gcs.config import load_config
from gcs.fleet import state as state_mod
from gcs.fleet.frames import RegionFrame
from gcs.fleet.state import Fleet, VehicleClock
from gcs.mission.observe import DetectionBuffer
from gcs.roster import Roster
from vehicles.core.config import CONFIG_DIR
from vehicles.geodesy import Origin
from vehicles.mavlink import link as link_mod
from vehicles.mavlink.dialect import load
from vehicles.mavlink.link import MavLink
from vehicles.mavlink.lograte import RateLimitFilter
from vehicles.mavlink.signing import Signing
from vehicles.protocols.commands import Requester

pytestmark = pytest.mark.unit

d = load()
KEY = bytes(range(1, 33))
VOLUME = 20_000


class Gcs:
    """The GCS's receive side as ``gcs serve`` wires it, without the socket."""

    def __init__(self, key: bytes | None = None) -> None:
        self.link = MavLink(d, sysid=255, compid=190, signing=Signing(key))
        self.fleet = Fleet(link_timeout_s=3.0)
        self.link.add_handler(self.fleet.feed)
        self.req = Requester(self.link)
        cfg = load_config(CONFIG_DIR / "demo.toml")
        self.buffer = DetectionBuffer(
            RegionFrame(Origin(cfg.origin.lat, cfg.origin.lon, cfg.origin.alt)), self.fleet.vehicles.get
        )
        self.buffer.open(set(range(1, 255)))  # every sysid's detections are taken: the handler runs on all
        self.fleet.detection_handlers.append(self.buffer.feed)
        self.roster = Roster()
        self.link.on_conflict = self.roster.on_link_conflict
        self.fleet.on_event = self.roster.on_fleet_event
        self.n = 0

    def feed(self, datagrams) -> None:
        for data in datagrams:
            self.n += 1
            # each sysid from its own port, as real vehicles; every 10th from another port (an intruder)
            sysid = source_sysid(data)
            intruder = self.n % 10 == 0 and sysid in self.link.peers
            port = 30000 + self.n % 3000 if intruder else 20000 + sysid
            self.link.on_datagram(data, ("127.0.0.1", port))
            if self.n % 97 == 0:
                self.fleet.watchdog()

    def check_bounds(self) -> None:
        link, st = self.link, self.link.stats
        assert st.handler_errors == 0, "a GCS handler raised (see the log)"
        assert len(link._parsers) <= link_mod.MAX_PARSERS
        assert len(link._unknown_logged) <= link_mod.MAX_UNKNOWN_LOGGED
        assert len(link._hijack_warned) <= link_mod.MAX_PARSERS + 1
        assert len(self.fleet.vehicles) <= 254 and len(link.peers) <= 254
        assert len(self.fleet.events) <= state_mod.MAX_EVENTS
        assert len(self.req._waiters) == 0
        assert len(self.roster.blocked) <= 254 and len(self.roster.watched) <= 256
        assert len(link.signing.streams) <= 4096


def test_corpus_is_committed_and_survived():
    corpus = load_corpus()
    assert len(corpus) >= 30
    gcs = Gcs()
    gcs.feed(corpus)
    gcs.check_bounds()
    assert gcs.link.stats.dropped_bad > 0 and gcs.link.stats.rx_messages > 0


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hypothesis_datagrams())
def test_gcs_link_and_handlers_survive_anything(datagrams):
    gcs = Gcs()
    gcs.feed(datagrams)
    gcs.check_bounds()


def test_gcs_volume_run_stays_bounded_and_logs_little(caplog):
    gcs = Gcs()
    flt = RateLimitFilter()
    kept: list[logging.LogRecord] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            kept.append(record)

    handler = Keep()
    handler.addFilter(flt)
    root = logging.getLogger()
    root.addHandler(handler)
    old = root.level
    root.setLevel(logging.INFO)
    try:
        gcs.feed(Fuzzer(seed=11).datagrams(VOLUME))
    finally:
        root.removeHandler(handler)
        root.setLevel(old)
    gcs.check_bounds()
    st = gcs.link.stats
    assert st.rx_messages > VOLUME // 4 and st.dropped_bad > 0 and st.unknown_messages > 0
    assert st.unknown_ids_unlogged > 0  # more unknown ids than are ever named in the log
    # The log is bounded whatever arrives: the filter let through a small share of what was asked.
    assert flt.limiter.suppressed > 0 and len(kept) < VOLUME // 10


def test_gcs_with_a_key_rejects_the_fuzz_before_any_handler():
    gcs = Gcs(key=KEY)
    gcs.feed(Fuzzer(seed=5).datagrams(5_000))
    gcs.check_bounds()
    st = gcs.link.stats
    assert st.verified == 0 and st.rx_messages == 0 and gcs.fleet.vehicles == {}
    assert st.rejected_unsigned > 0 and st.rejected_bad_signature > 0


def test_fuzzed_detections_never_become_non_finite_positions():
    """What the tracker is fed: a NaN or infinite target position must not get through."""
    gcs = Gcs()
    fz = Fuzzer(seed=3, sysids=[1])
    gcs.feed(
        [
            fz.frame(d.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)),
            fz.frame(d.MAVLink_local_position_ned_message(1, 0, 0, 0, 0, 0, 0)),
            fz.frame(d.MAVLink_global_position_int_message(1, 473977420, 85455940, 488000, 0, 0, 0, 0, 0)),
        ]
    )
    for _ in range(2000):
        gcs.n = 0  # keep every frame on sysid 1's own port
        gcs.feed([fz.frame(fz.message(511))])  # TARGET_RELATIVE with extreme fields
    # Every fuzzed detection either stopped at the link boundary (gcs/fleet/inbound.py) or reached the buffer,
    # which keeps only finite positions: none got lost without being counted.
    at_boundary = sum(n for k, n in gcs.fleet.inbound.dropped.items() if k.startswith("TARGET_RELATIVE"))
    assert gcs.buffer.received > 100 and gcs.buffer.received + at_boundary > 1000, (gcs.buffer, at_boundary)
    assert all(math.isfinite(x) and math.isfinite(y) for x, y in gcs.buffer.latest.values()), (
        "a non-finite detection was kept for the tracker"
    )


# ------------------------------------------------------------------ the emulator
@pytest.fixture(scope="module")
def sim_fleet():
    from sim_vehicles.config import load_emulator_config
    from sim_vehicles.fleet import EmulatedFleet, FleetSpec

    cfg = load_emulator_config(CONFIG_DIR / "demo.toml")
    return EmulatedFleet(cfg, FleetSpec(count=3), seed=1)


def _sim_feed(sim, datagrams, ticks_every: int = 50) -> None:
    for i, data in enumerate(datagrams):
        v = sim.vehicles[i % len(sim.vehicles)]
        v.link.datagram_received(data, ("127.0.0.1", 30000 + i % 40))
        if i % ticks_every == 0:
            sim.ticks += 1
            t = sim.ticks * sim.dt
            for veh in sim.vehicles:
                veh.advance(t, sim.dt)
            sim._geodetic(t)
            for veh in sim.vehicles:
                veh.publish(t)


def _sim_check(sim) -> None:
    for v in sim.vehicles:
        c = v.link.counters
        assert c.handler_errors == 0, f"sysid {v.sysid}: a vehicle handler raised"
        assert len(v.link.peers) <= 16
        assert np.all(np.isfinite(v.ap.pos)), f"sysid {v.sysid}: position became non-finite"


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(hypothesis_datagrams())
def test_emulator_link_and_vehicle_survive_anything(sim_fleet, datagrams):
    _sim_feed(sim_fleet, datagrams)
    _sim_check(sim_fleet)


def test_emulator_volume_run(sim_fleet):
    _sim_feed(sim_fleet, Fuzzer(seed=12, targets=(0, 1, 2, 3)).datagrams(VOLUME // 2))
    _sim_check(sim_fleet)
    total = sum(v.link.counters.rx_messages for v in sim_fleet.vehicles)
    assert total > VOLUME // 10


def test_stray_clocks_do_not_set_ours():
    """Found by the e2e fuzz: strays' fuzzed time_boot_ms moved the median clock and starved the heartbeat."""
    t = [0.0]
    clock = VehicleClock(clock=lambda: t[0])
    clock.follow({1})
    for i in range(40):
        t[0] = i * 0.1
        clock.observe(1, int(i * 100 * 10))  # the flown vehicle at x10
        for stray in range(50, 60):
            clock.observe(stray, (2**32 - 1) if i % 2 else 0)
    assert clock.scale == pytest.approx(10.0)
