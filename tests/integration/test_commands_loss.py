"""Commands on a lossy link: re-sent within their budget, answered through the impairment proxy."""

from __future__ import annotations

import asyncio

import pytest
from command_harness import autopilot_version, commanded_peer
from mav_peer import Peer, settle
from pymavlink.dialects.v20 import common as dialect

from sim_vehicles.netem.impairment import Impairment
from sim_vehicles.netem.model import DOWN, UP, DirectionModel, stream
from sim_vehicles.netem.proxy import UdpProxy
from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import CommandTimeout, Requester, send_schedule

pytestmark = pytest.mark.integration

ARM = 400


def test_schedule_keeps_the_budget_and_never_sends_fewer():
    assert send_schedule(1.0, 3, None) == (1.0, 4)  # the plain protocol
    assert send_schedule(1.0, 3, 0.25) == (0.25, 16)  # same 4 s, 16 sends
    assert send_schedule(1.0, 3, 2.0) == (1.0, 4)  # a resend slower than the timeout changes nothing
    assert send_schedule(0.3, 0, 0.1) == (0.1, 3)


def rig(answer, resend_s):
    return commanded_peer(answer, timeout_s=0.4, retries=1, resend_s=resend_s)


def test_resends_within_the_budget_with_confirmation_counting_up():
    async def body():
        async with rig(lambda m: [], resend_s=0.1) as (_link, req, _peer, seen):
            with pytest.raises(CommandTimeout, match="8 attempts of 0.10 s"):
                await req.command_long(1, ARM, (1,))
            assert await settle(lambda: len(seen) == 8)
            assert [m.confirmation for m in seen] == list(range(8))

    asyncio.run(asyncio.wait_for(body(), 20))


def test_the_fifth_send_answered_is_success():
    async def body():
        def fifth_time(m):
            return [dialect.MAV_RESULT_ACCEPTED] if m.confirmation == 4 else []

        async with rig(fifth_time, resend_s=0.1) as (_link, req, _peer, seen):
            ack = await req.command_long(1, ARM, (1,))
            assert ack.result == dialect.MAV_RESULT_ACCEPTED and req.retried == 4
            assert [m.confirmation for m in seen] == [0, 1, 2, 3, 4]

    asyncio.run(asyncio.wait_for(body(), 20))


def test_every_command_answered_through_20_percent_loss_each_way():
    """10 peers that always answer, behind the proxy at 20 % loss, 10 % reordering, 50 +- 25 ms each way,
    20 commands to each (one at a time per peer: the requester matches an ACK by sysid and command).

    Without re-sends 4 attempts fail together 0.36^4 = 1.7 % of the time: 3.4 of 200 expected, none
    with probability 3 %; with re-sends every 0.25 s in the same 4 s, 0.36^16 = 8e-8 each."""

    async def body():
        link = MavLink(dialect, sysid=255)
        gcs_addr = await link.open("127.0.0.1", 0)
        imp = Impairment(loss=0.2, reorder=0.1, delay_s=0.05, jitter_s=0.025)
        px = UdpProxy(
            ("127.0.0.1", 0),
            gcs_addr,
            DirectionModel(imp, stream(5, UP)),
            DirectionModel(imp, stream(5, DOWN)),
        )
        px_addr = await px.start()
        peers = [await Peer(sysid).open() for sysid in range(1, 11)]

        def answering(peer):
            def on_message(m, addr):
                if m.get_type() == "COMMAND_LONG":
                    peer.send(dialect.MAVLink_command_ack_message(m.command, 0, 0, 0, 255, 190), addr)

            return on_message

        for peer in peers:
            peer.on_message = answering(peer)
        req = Requester(link, timeout_s=1.0, retries=3, resend_s=0.25)

        async def twenty(sysid: int) -> list:
            out = []
            for i in range(20):
                try:
                    await req.command_long(sysid, 511, (33, 1e5 + i))
                    out.append(None)
                except CommandTimeout as exc:
                    out.append(exc)
            return out

        try:
            for _ in range(100):  # until a heartbeat of each crossed the proxy
                for peer in peers:
                    peer.heartbeat(px_addr)
                if await settle(lambda: len(link.peers) == 10, timeout=0.1):
                    break
            assert len(link.peers) == 10, f"heartbeats of only {sorted(link.peers)} crossed the proxy"
            results = [r for rs in await asyncio.gather(*(twenty(s) for s in range(1, 11))) for r in rs]
            failed = [r for r in results if r is not None]
            assert not failed, failed[:3]
            assert req.retried > 40  # the loss was real: many commands needed a re-send
        finally:
            for peer in peers:
                peer.close()
            px.close(), link.close()

    asyncio.run(asyncio.wait_for(body(), 120))


def test_a_requested_message_lost_after_its_ack_is_requested_again():
    async def body():
        requests = []

        def ack_and_the_third_time_the_message(m):
            requests.append(m)  # the first two answers "lost": only the ACK came back
            return [0, autopilot_version(0xABCDEF)] if len(requests) == 3 else [0]

        async with commanded_peer(
            ack_and_the_third_time_the_message, timeout_s=0.2, retries=3, resend_s=0.05
        ) as (_link, req, _peer, _seen):
            msg = await req.request_message(1, 148, "AUTOPILOT_VERSION")
            assert msg.uid == 0xABCDEF and len(requests) == 3

    asyncio.run(asyncio.wait_for(body(), 20))
