"""The GCS link with a signing key, over real loopback UDP: what gets in, what is counted, what is sent.

Every "never reached" below is checked after a counter proves the frame was processed, so a
frame still in flight cannot make a test pass.
"""

from __future__ import annotations

import asyncio

import pytest
from mav_peer import Peer, closing_all, settle
from pymavlink.dialects.v20 import common as dialect

from gcs.fleet.state import Fleet
from gcs.records import TlogWriter
from gcs.roster import Roster
from vehicles.mavlink import signing as sg
from vehicles.mavlink.link import MavLink
from vehicles.mavlink.signing import Signing, Verdict

pytestmark = pytest.mark.integration

KEY = bytes(range(1, 33))
WRONG = bytes(range(201, 233))
WAIT = 10.0


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


class SignedPeer(Peer):
    """A vehicle on loopback that signs with ``key`` (None: unsigned) and checks what it receives."""

    def __init__(self, sysid: int, key: bytes | None, link_id: int = 0) -> None:
        super().__init__(sysid)
        self.signer = Signing(key, link_id=link_id)
        self.signer.attach(self.mav)
        self.checker = Signing(KEY)
        self.verdicts: list[Verdict] = []

    def pack(self, msg, mavlink1: bool = False) -> bytes:
        self.signer.prepare(self.mav)
        return super().pack(msg, mavlink1)


async def _setup(tmp_path=None, key=KEY):
    tlog = TlogWriter(tmp_path / "t.tlog") if tmp_path is not None else None
    link = MavLink(
        dialect,
        sysid=255,
        compid=190,
        link_timeout_s=5.0,
        recorder=tlog,
        signing=Signing(key, allow_unsigned={sg.MSGID_RADIO_STATUS}),
    )
    await link.open("127.0.0.1", 0)
    fleet = Fleet()
    link.add_handler(fleet.feed)
    roster = Roster()
    link.on_conflict = roster.on_link_conflict
    return link, fleet, roster, tlog


def position(lat: int) -> object:
    return dialect.MAVLink_global_position_int_message(1, lat, 85_000_000, 500_000, 10_000, 0, 0, 0, 0)


def test_signed_vehicle_is_heard_and_intruders_are_counted_not_heard():
    async def body():
        link, fleet, roster, _ = await _setup()
        owner = await SignedPeer(1, KEY).open()
        unsigned, wrong = await SignedPeer(1, None).open(), await SignedPeer(1, WRONG).open()
        try:
            owner.heartbeat(link.local_address)
            owner.send(position(473_000_000), link.local_address)
            assert await settle(lambda: fleet.vehicles.get(1) and fleet.vehicles[1].lat is not None, WAIT)
            for _ in range(10):
                unsigned.heartbeat(link.local_address)
                unsigned.send(position(0), link.local_address)
                wrong.heartbeat(link.local_address)
                wrong.send(position(0), link.local_address)
            assert await settle(
                lambda: link.stats.rejected_unsigned == 20 and link.stats.rejected_bad_signature == 20, WAIT
            ), vars(link.stats)
            assert fleet.vehicles[1].lat == pytest.approx(47.3)  # the false positions never arrived
            assert fleet.vehicles[1].messages == 2
            assert (
                link.stats.dropped_hijack == 0 and roster.blocked == {}
            )  # rejected before any address logic
            assert link.peers[1].address == owner.address
            assert link.stats.verified == 2
        finally:
            for p in (owner, unsigned, wrong):
                p.close()
            link.close()

    run(body())


def test_trap_a_over_the_wire_a_forged_future_timestamp_blocks_nothing():
    async def body():
        link, fleet, _, _ = await _setup()
        owner = await SignedPeer(1, KEY).open()
        forger = await SignedPeer(1, WRONG).open()
        with closing_all(owner, forger, link):
            owner.heartbeat(link.local_address)
            assert await settle(lambda: 1 in fleet.vehicles, WAIT)
            forger.signer.timestamp = sg.TIMESTAMP_MAX - 100  # its next frames claim the far future
            for _ in range(5):
                forger.heartbeat(link.local_address)
            assert await settle(lambda: link.stats.rejected_bad_signature == 5, WAIT)
            for _ in range(5):
                owner.heartbeat(link.local_address)
            assert await settle(lambda: fleet.vehicles[1].messages == 6, WAIT), vars(link.stats)
            assert link.stats.rejected_replay == 0

    run(body())


def test_trap_b_over_the_wire_allow_listed_type_needs_no_signature_but_a_bad_one_is_refused():
    async def body():
        link, fleet, roster, _ = await _setup()
        radio: list = []
        link.add_handler(lambda m: radio.append(m) if m.get_type() == "RADIO_STATUS" else None, unsigned=True)
        owner = await SignedPeer(1, KEY).open()
        unsigned, wrong = await SignedPeer(1, None).open(), await SignedPeer(1, WRONG).open()
        status = dialect.MAVLink_radio_status_message(200, 180, 90, 10, 5, 0, 0)
        try:
            owner.heartbeat(link.local_address)
            assert await settle(lambda: 1 in fleet.vehicles, WAIT)
            unsigned.send(status, link.local_address)  # from another port: the exception, not a conflict
            wrong.send(status, link.local_address)
            assert await settle(
                lambda: link.stats.unsigned_allowed == 1 and link.stats.rejected_bad_signature == 1, WAIT
            ), vars(link.stats)
            assert len(radio) == 1  # only the unsigned one, only to the handler that asked
            assert fleet.vehicles[1].messages == 1  # an allowed unsigned frame keeps no vehicle alive
            assert link.stats.dropped_hijack == 0 and roster.blocked == {}
        finally:
            for p in (owner, unsigned, wrong):
                p.close()
            link.close()

    run(body())


def test_trap_c_link_without_key_counts_signed_frames_as_unverified():
    async def body():
        link, fleet, _, _ = await _setup(key=None)
        v = await SignedPeer(1, WRONG).open()
        with closing_all(v, link):
            v.heartbeat(link.local_address)
            assert await settle(lambda: 1 in fleet.vehicles, WAIT)
            assert link.stats.unverified_signed == 1 and link.stats.verified == 0
            assert not link.stats.signing_enabled

    run(body())


def test_replayed_genuine_frames_are_refused_from_any_address():
    async def body():
        link, fleet, _, _ = await _setup()
        owner = await SignedPeer(1, KEY).open()
        sniffer = await Peer(1).open()
        with closing_all(owner, sniffer, link):
            frames = [owner.pack(dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)) for _ in range(3)]
            for f in frames:
                owner.send_raw(f, link.local_address)
            assert await settle(lambda: link.stats.verified == 3, WAIT)
            for f in frames:
                owner.send_raw(f, link.local_address)  # from the vehicle's own address
                sniffer.send_raw(f, link.local_address)  # and from elsewhere
            assert await settle(lambda: link.stats.rejected_replay == 6, WAIT), vars(link.stats)
            assert fleet.vehicles[1].messages == 3 and link.stats.dropped_hijack == 0

    run(body())


def test_gcs_signs_what_it_sends_and_keeps_the_key_out_of_the_tlog(tmp_path):
    async def body():
        link, fleet, _, tlog = await _setup(tmp_path)
        v = await SignedPeer(1, KEY).open()
        with closing_all(v, link):
            v.heartbeat(link.local_address)
            assert await settle(lambda: 1 in fleet.vehicles, WAIT)
            link.send(1, link.heartbeat_message())
            link.send(1, link.signing.setup_signing_message(dialect, 1))  # what provisioning would send
            assert await settle(lambda: len(v.received) == 2, WAIT)
            verdicts = [v.checker.check(bytes(m.get_msgbuf())) for m in v.received]
            assert verdicts == [Verdict.VERIFIED, Verdict.VERIFIED]
            assert link.stats.redacted == 1
        tlog.close()
        data = (tmp_path / "t.tlog").read_bytes()
        assert KEY not in data and KEY.hex().encode() not in data
        assert tlog.frames == 2  # the vehicle's heartbeat and ours; SETUP_SIGNING left out

    run(body())


def test_two_addresses_verified_for_one_sysid_block_it_in_the_roster():
    async def body():
        link, fleet, roster, _ = await _setup()
        a, b = await SignedPeer(4, KEY).open(), await SignedPeer(4, KEY, link_id=1).open()
        with closing_all(a, b, link):
            a.heartbeat(link.local_address)
            assert await settle(lambda: 4 in fleet.vehicles, WAIT)
            b.heartbeat(link.local_address)  # holds the key too: a second device with this sysid
            assert await settle(lambda: link.stats.dropped_hijack == 1, WAIT)
            assert 4 in roster.blocked and "two addresses" in roster.blocked[4]
            assert roster.eligible(fleet, [4]) == []
            assert roster.resolve(4) and roster.eligible(fleet, [4]) == [4]

    run(body())


def test_roster_asks_a_named_vehicle_for_its_uid_and_flies_only_the_right_one():
    """``[gcs] vehicles`` with a uid: identify() requests AUTOPILOT_VERSION; a wrong uid blocks the sysid."""
    from gcs.config_gcs import GcsConfig
    from vehicles.protocols.commands import Requester

    async def body():
        link, fleet, _, _ = await _setup()
        req = Requester(link, timeout_s=2.0, retries=2)
        roster = Roster.from_config(
            GcsConfig.model_validate(
                {"vehicles": [{"sysid": 1, "uid": "0xabc"}, {"sysid": 2, "uid": "0xabc"}]}
            )
        )
        fleet.on_event = roster.on_fleet_event
        right, wrong = SignedPeer(1, KEY), SignedPeer(2, KEY)
        for peer, uid in ((right, 0xABC), (wrong, 0xDEF)):

            def answer(m, addr, peer=peer, uid=uid):
                if m.get_type() == "COMMAND_LONG" and m.command == 512 and int(m.param1) == 148:
                    peer.send(dialect.MAVLink_command_ack_message(512, 0, 0, 0, 255, 190), addr)
                    peer.send(
                        dialect.MAVLink_autopilot_version_message(
                            0, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
                        ),
                        addr,
                    )

            peer.on_message = answer
            await peer.open()
        task = asyncio.create_task(
            roster.identify(fleet, lambda s: req.request_message(s, 148, "AUTOPILOT_VERSION"))
        )
        try:
            right.heartbeat(link.local_address)
            wrong.heartbeat(link.local_address)
            assert await settle(lambda: 1 in fleet.vehicles and 2 in fleet.vehicles, WAIT)
            assert roster.eligible(fleet, [1, 2]) == []  # no uid known yet
            assert await settle(
                lambda: fleet.vehicles[1].uid is not None and fleet.vehicles[2].uid is not None, WAIT
            ), "AUTOPILOT_VERSION was not requested or not answered"
            assert roster.eligible(fleet, [1, 2]) == [1]
            assert "0xdef" in roster.blocked[2]
        finally:
            task.cancel()
            right.close(), wrong.close(), link.close()

    run(body())
