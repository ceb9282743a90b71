"""The on-board fence: the ground's mission-protocol client against the emulator's store, over real UDP.

The vehicle side here is :class:`sim_vehicles.mission_store.MissionStore` behind a real loopback
socket (tests/support/mav_peer.py); the link in between can drop datagrams on purpose, so both sides'
retries are exercised, not just the happy path.
"""

from __future__ import annotations

import asyncio
import itertools

import pytest
from mav_peer import Peer, settle
from pymavlink.dialects.v20 import common as dialect

from sim_vehicles.mission_store import MissionStore
from vehicles.geodesy import Origin, local_to_global
from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import Requester
from vehicles.protocols.fence import (
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    Polygon,
    differences,
    inclusion_fence,
    polygons_of,
)
from vehicles.protocols.mission_protocol import (
    MISSION_TYPE_FENCE,
    MissionError,
    MissionItem,
    download,
    upload,
)

ORIGIN = Origin(47.397742, 8.545594, 488.0)


def to_geodetic(p):
    lat, lon, alt = local_to_global(ORIGIN, *p)
    return float(lat), float(lon), float(alt)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


# ---------------------------------------------------------------------------------------- pure
@pytest.mark.unit
def test_inclusion_fence_is_the_region_grown_by_the_margin():
    items = inclusion_fence(to_geodetic, 360.0, 200.0, 10.0)
    assert [it.seq for it in items] == [0, 1, 2, 3]
    assert all(it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION and it.param1 == 4 for it in items)
    (poly,), problems = polygons_of(items)
    assert problems == []
    inside = to_geodetic((-9.0, 195.0, 0.0))
    outside_w = to_geodetic((-11.0, 100.0, 0.0))
    outside_n = to_geodetic((100.0, 211.0, 0.0))
    assert poly.contains(*inside[:2])
    assert not poly.contains(*outside_w[:2]) and not poly.contains(*outside_n[:2])


@pytest.mark.unit
def test_malformed_fences_are_named():
    good = inclusion_fence(to_geodetic, 100.0, 100.0, 0.0)
    _, problems = polygons_of(good[:2])
    assert problems and "incomplete" in problems[0]
    circle = MissionItem(0, 0, 5003, param1=50.0)
    _, problems = polygons_of([circle])
    assert problems == ["item 0: command 5003 not supported"]


@pytest.mark.unit
def test_differences_name_each_changed_field_and_accept_equivalent_frames():
    sent = inclusion_fence(to_geodetic, 100.0, 100.0, 5.0)
    same_other_frame = [MissionItem(**{**it.__dict__, "frame": 5}) for it in sent]
    assert differences(sent, same_other_frame) == []
    moved = list(sent)
    moved[2] = MissionItem(**{**sent[2].__dict__, "x": sent[2].x + 500})
    diff = differences(sent, moved)
    assert len(diff) == 1 and diff[0].startswith("item 2: vertex")
    assert differences(sent, sent[:3]) == ["3 items read back, 4 uploaded"]


@pytest.mark.unit
def test_polygon_contains_follows_the_even_odd_rule_on_a_concave_shape():
    # A "U": the notch in the middle is outside.
    u = Polygon(((0, 0), (0, 3), (3, 3), (3, 2), (1, 2), (1, 1), (3, 1), (3, 0)))
    assert all(u.contains(*p) for p in [(0.5, 0.5), (0.5, 2.5), (2.5, 0.5), (2.5, 2.5)])
    assert not u.contains(2.0, 1.5)  # in the notch
    assert not u.contains(-0.1, 1.0) and not u.contains(1.0, 3.1)


# ------------------------------------------------------------------------------- over real UDP
class FenceVehicle:
    """A real UDP peer whose mission protocol is the emulator's :class:`MissionStore`.

    ``drop`` decides, per received message, whether the vehicle pretends it never arrived.
    """

    def __init__(self, sysid: int = 1, drop=lambda n, m: False, lose_sent=lambda m: False) -> None:
        self.peer = Peer(sysid)
        self.drop, self.lose_sent = drop, lose_sent
        self.counter = itertools.count()
        self.addr = None
        self.polygons: list = []
        self.store = MissionStore(self.peer.mav, self._send, on_fence=self._fence, retry_s=0.2)
        self.ticker: asyncio.Task | None = None

    def _fence(self, polygons):
        self.polygons = polygons

    def _send(self, msg):
        if self.addr is not None and not self.lose_sent(msg):
            self.peer.send(msg, self.addr)

    def _on(self, m, addr):
        self.addr = addr
        if self.drop(next(self.counter), m):
            return
        now = asyncio.get_running_loop().time()
        src = (m.get_srcSystem(), m.get_srcComponent())
        t = m.get_type()
        if t == "MISSION_COUNT":
            self.store.on_count(m, src, now)
        elif t == "MISSION_ITEM_INT":
            self.store.on_item(m, src, now)
        elif t == "MISSION_REQUEST_LIST":
            self.store.on_request_list(m, src)
        elif t == "MISSION_REQUEST_INT":
            self.store.on_request_item(m, src)
        elif t == "MISSION_CLEAR_ALL":
            self.store.on_clear_all(m, src)

    async def _tick(self):
        loop = asyncio.get_running_loop()
        while True:
            self.store.tick(loop.time())
            await asyncio.sleep(0.02)  # pacing: the fake vehicle's 50 Hz timer, not a synchronisation

    async def open(self, link: MavLink) -> FenceVehicle:
        await self.peer.open()
        self.peer.on_message = self._on
        self.peer.heartbeat(link.local_address)
        self.ticker = asyncio.create_task(self._tick())
        assert await settle(lambda: self.peer.sysid in link.peers, 10.0), "the GCS never heard the vehicle"
        return self

    def close(self):
        if self.ticker is not None:
            self.ticker.cancel()
        self.peer.close()


def over_udp(scenario, drop=lambda n, m: False, lose_sent=lambda m: False):
    """Run ``await scenario(req, veh)`` against a :class:`FenceVehicle` over loopback (dropping what ``drop``
    says of what the vehicle receives, and what ``lose_sent`` says of what it sends)."""

    async def body():
        link = MavLink(dialect, sysid=255)
        await link.open("127.0.0.1", 0)
        veh = await FenceVehicle(drop=drop, lose_sent=lose_sent).open(link)
        try:
            await scenario(Requester(link, timeout_s=0.3, retries=5), veh)
        finally:
            veh.close(), link.close()

    run(body())


@pytest.mark.integration
def test_fence_upload_then_read_back_is_identical_and_enforced_by_the_store():
    async def scenario(req, veh):
        fence = inclusion_fence(to_geodetic, 360.0, 360.0, 20.0)
        await upload(req, 1, fence, MISSION_TYPE_FENCE, timeout_s=0.3)
        assert veh.store.fence_items == fence and len(veh.polygons) == 1
        back = await download(req, 1, MISSION_TYPE_FENCE, timeout_s=0.3)
        assert differences(fence, back) == []

    over_udp(scenario)


@pytest.mark.integration
def test_upload_and_download_survive_a_link_that_drops_every_third_datagram():
    async def scenario(req, veh):
        fence = inclusion_fence(to_geodetic, 360.0, 360.0, 20.0)
        await upload(req, 1, fence, MISSION_TYPE_FENCE, timeout_s=0.3, retries=10)
        back = await download(req, 1, MISSION_TYPE_FENCE, timeout_s=0.3, retries=10)
        assert differences(fence, back) == []

    over_udp(scenario, drop=lambda n, m: n % 3 == 1)


@pytest.mark.integration
def test_a_malformed_fence_is_refused_and_the_one_in_force_kept():
    async def scenario(req, veh):
        fence = inclusion_fence(to_geodetic, 360.0, 360.0, 20.0)
        await upload(req, 1, fence, MISSION_TYPE_FENCE, timeout_s=0.3)
        with pytest.raises(MissionError) as err:
            await upload(req, 1, fence[:2], MISSION_TYPE_FENCE, timeout_s=0.3)
        assert err.value.result == 5 and "INVALID" in str(err.value)
        assert veh.store.fence_items == fence

    over_udp(scenario)


@pytest.mark.integration
def test_a_vehicle_that_never_answers_gives_a_typed_error_not_a_hang():
    async def scenario(req, veh):
        with pytest.raises(MissionError) as err:
            await upload(
                req, 1, inclusion_fence(to_geodetic, 10, 10, 0), MISSION_TYPE_FENCE, timeout_s=0.1, retries=2
            )
        assert "no answer after 3 tries" in str(err.value)

    over_udp(scenario, drop=lambda n, m: m.get_type().startswith("MISSION"))


@pytest.mark.integration
def test_a_transfer_lost_whole_is_tried_again_before_the_vehicle_is_refused():
    from gcs.config_failsafe import FailsafeConfig
    from gcs.onboard.limits import Firmware, OnboardPolicy, secure

    # The first dozen mission messages never arrive: the first transfer dies of silence, the next works.
    async def scenario(req, veh):
        report = await secure(
            req,
            Firmware(1, "generic"),
            OnboardPolicy(FailsafeConfig(), to_geodetic, 360.0, 360.0, 10.0, 120.0, 255, 0.1),
        )
        assert report.fence == "verified" and report.ok, report
        assert report.failsafe == "unknown"  # a generic stack: its parameters are not known to the GCS

    over_udp(scenario, drop=lambda n, m: m.get_type().startswith("MISSION") and n < 12)


@pytest.mark.integration
def test_a_lost_final_ack_is_settled_by_the_read_back():
    """The vehicle commits the last item and its MISSION_ACK is lost: it never sends that ACK again (a
    repeated last item is ignored once committed), so the upload cannot be confirmed by its own
    protocol -- the read-back says the fence is on board.  (Under 20 % loss a lost final ACK once
    failed all three attempts of a mission's fence transfer.)"""
    from gcs.config_failsafe import FailsafeConfig
    from gcs.onboard.limits import Firmware, OnboardPolicy, secure

    async def scenario(req, veh):
        fence = inclusion_fence(to_geodetic, 360.0, 360.0, 20.0)
        with pytest.raises(MissionError) as err:
            await upload(req, 1, fence, MISSION_TYPE_FENCE, timeout_s=0.1, retries=2)
        assert err.value.unconfirmed and "no MISSION_ACK for the last item" in str(err.value)
        assert veh.store.fence_items == fence  # it was on board all along
        report = await secure(
            req,
            Firmware(1, "generic"),
            OnboardPolicy(FailsafeConfig(), to_geodetic, 360.0, 360.0, 10.0, 120.0, 255, 0.1),
        )
        assert report.fence == "verified" and report.ok, report

    over_udp(scenario, lose_sent=lambda m: m.get_type() == "MISSION_ACK")


@pytest.mark.integration
def test_silence_before_the_last_item_is_not_taken_for_a_lost_ack():
    async def scenario(req, veh):
        with pytest.raises(MissionError) as err:
            await upload(
                req,
                1,
                inclusion_fence(to_geodetic, 360.0, 360.0, 20.0),
                MISSION_TYPE_FENCE,
                timeout_s=0.1,
                retries=2,
            )
        assert not err.value.unconfirmed, (
            err.value
        )  # the vehicle gave the transfer up: an answer, not a lost ACK

    over_udp(scenario, drop=lambda n, m: m.get_type() == "MISSION_ITEM_INT" and m.seq >= 2)


@pytest.mark.integration
def test_a_vehicle_declaring_no_fence_missions_is_not_asked_under_best_effort_but_is_when_required():
    """MAVSDK's server plugins declare MAVLink 2 only in AUTOPILOT_VERSION and never answer a fence
    MISSION_COUNT: three transfers of silence cost a mission 18 s of pre-flight.  Under best effort such a
    vehicle is not asked at all; under "required" a declaration is not a proof, so it is asked (and this one,
    which does hold fences, is verified)."""
    from gcs.config_failsafe import FailsafeConfig
    from gcs.onboard.limits import Firmware, OnboardPolicy, declares_no_fence, secure

    mavlink2_only = 8192
    assert declares_no_fence(mavlink2_only) and not declares_no_fence(mavlink2_only | 16384)
    assert not declares_no_fence(None)  # no AUTOPILOT_VERSION: unknown, so asked

    async def scenario(req, veh):
        asked = []
        veh.peer.on_message = lambda m, addr: (asked.append(m.get_type()), FenceVehicle._on(veh, m, addr))
        report = await secure(
            req,
            Firmware(1, "generic", mavlink2_only),
            OnboardPolicy(
                FailsafeConfig(fence="best_effort"), to_geodetic, 360.0, 360.0, 10.0, 120.0, 255, 0.1
            ),
        )
        assert report.fence.startswith("not carried (best effort): its AUTOPILOT_VERSION declares no FENCE")
        assert report.ok and not [t for t in asked if t.startswith("MISSION")] and veh.store.fence_items == []
        report = await secure(
            req,
            Firmware(1, "generic", mavlink2_only),
            OnboardPolicy(FailsafeConfig(fence="required"), to_geodetic, 360.0, 360.0, 10.0, 120.0, 255, 0.1),
        )
        assert report.fence == "verified" and "MISSION_COUNT" in asked

    over_udp(scenario)


@pytest.mark.unit
def test_the_legacy_fence_is_return_point_vertices_and_the_first_vertex_again():
    """ArduCopter before 4.0 (AC_PolyFence_loader): point 0 inside the polygon, 1..N the vertices, N + 1 = 1;
    what is compared after a read-back is what a float32 holds (FENCE_POINT carries floats)."""
    from gcs.onboard.fence_legacy import as_float32, items_of, points_of

    fence = inclusion_fence(to_geodetic, 360.0, 360.0, 10.0)
    centre = to_geodetic((180.0, 180.0, 0.0))[:2]
    points = points_of(fence, centre)
    assert len(points) == len(fence) + 2 and points[0] == centre and points[1] == points[-1]
    back = items_of([(as_float32(a), as_float32(b)) for a, b in points])  # what the vehicle sends back
    assert differences(items_of(points), back) == []
    # float32 keeps a vertex within ~0.5 m (50 degE7) of the one uploaded
    assert all(abs(a.x - b.x) < 50 and abs(a.y - b.y) < 50 for a, b in zip(fence, back, strict=True))
