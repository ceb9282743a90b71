"""The request/response helper against a real UDP peer that answers as the test decides."""

from __future__ import annotations

import asyncio

import pytest
from command_harness import autopilot_version, commanded_peer
from mav_peer import Peer, settle
from pymavlink.dialects.v20 import common as dialect
from waiting import quiet_for

from vehicles.protocols.commands import CommandDenied, CommandFailed, CommandTimeout, CommandUnsupported

pytestmark = pytest.mark.integration

ARM = 400
# The ack timeout: 20x the worst event-loop stall measured beside two CPU hogs (45 ms),
# so an answered command is never retried by accident; the retry tests pay 4x it.
ACK_TIMEOUT_S = 1.0


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20))


def rig(answer):
    """The link, requester, peer and the commands it saw; the peer answers each command ``answer(msg)``."""
    return commanded_peer(answer, timeout_s=ACK_TIMEOUT_S, retries=3)


def test_accepted_immediately_returns_the_ack():
    async def body():
        async with rig(lambda m: [dialect.MAV_RESULT_ACCEPTED]) as (_link, req, _peer, seen):
            ack = await req.command_long(1, ARM, (1,))
            assert ack.result == dialect.MAV_RESULT_ACCEPTED and ack.command == ARM
            assert [m.confirmation for m in seen] == [0]
            assert seen[0].param1 == 1.0 and seen[0].target_system == 1

    run(body())


def test_unanswered_command_is_retried_with_confirmation_counting_up_then_times_out():
    async def body():
        async with rig(lambda m: []) as (_link, req, _peer, seen):
            with pytest.raises(CommandTimeout) as info:
                await req.command_long(1, ARM, (1,))
            assert info.value.sysid == 1 and info.value.command == ARM
            assert await settle(lambda: len(seen) == 4)
            assert [m.confirmation for m in seen] == [0, 1, 2, 3]

    run(body())


def test_answer_to_a_retry_succeeds():
    async def body():
        def third_time(m):
            return [dialect.MAV_RESULT_ACCEPTED] if m.confirmation == 2 else []

        async with rig(third_time) as (_link, req, _peer, seen):
            ack = await req.command_long(1, ARM, (1,))
            assert ack.result == dialect.MAV_RESULT_ACCEPTED
            assert [m.confirmation for m in seen] == [0, 1, 2]
            assert req.retried == 2

    run(body())


@pytest.mark.parametrize(
    "result,error",
    [
        (dialect.MAV_RESULT_DENIED, CommandDenied),
        (dialect.MAV_RESULT_UNSUPPORTED, CommandUnsupported),
        (dialect.MAV_RESULT_FAILED, CommandFailed),
    ],
)
def test_refusals_raise_typed_errors_without_retrying(result, error):
    async def body():
        async with rig(lambda m: [result]) as (_link, req, _peer, seen):
            with pytest.raises(error) as info:
                await req.command_long(1, ARM, (1,))
            assert info.value.result == result
            await quiet_for(1.5 * ACK_TIMEOUT_S, "a retry of a refused command", lambda: len(seen) > 1)
            assert len(seen) == 1

    run(body())


def test_temporarily_rejected_is_retried_then_denied():
    async def body():
        async with rig(lambda m: [dialect.MAV_RESULT_TEMPORARILY_REJECTED]) as (_link, req, _peer, seen):
            with pytest.raises(CommandDenied):
                await req.command_long(1, ARM, (1,))
            assert len(seen) == 4

    run(body())


def test_in_progress_waits_for_the_final_answer():
    async def body():
        in_progress = [dialect.MAV_RESULT_IN_PROGRESS] * 2 + [dialect.MAV_RESULT_ACCEPTED]
        async with rig(lambda m: in_progress) as (_link, req, _peer, seen):
            ack = await req.command_long(1, ARM, (1,))
            assert ack.result == dialect.MAV_RESULT_ACCEPTED
            assert len(seen) == 1

    run(body())


def test_ack_for_another_command_or_vehicle_does_not_satisfy_the_waiter():
    async def body():
        other = await Peer(2).open()
        async with rig(lambda m: []) as (link, req, peer, seen):
            try:
                other.heartbeat(link.local_address)
                assert await settle(lambda: 2 in link.peers)

                async def wrong_answers():
                    await settle(lambda: seen)
                    to = link.local_address
                    other.send(dialect.MAVLink_command_ack_message(ARM, 0, 0, 0, 255, 190), to)
                    peer.send(dialect.MAVLink_command_ack_message(176, 0, 0, 0, 255, 190), to)

                helper = asyncio.create_task(wrong_answers())
                with pytest.raises(CommandTimeout):
                    await req.command_long(1, ARM, (1,), retries=0, timeout=0.3)
                await helper
            finally:
                other.close()

    run(body())


def test_request_message_registers_before_sending_and_returns_the_message():
    async def body():
        # The message arrives *before* the ACK: only a waiter registered before the command was sent
        # can catch it.
        def version_then_ack(m):
            return [autopilot_version(0xABCDEF), dialect.MAV_RESULT_ACCEPTED] if m.command == 512 else []

        async with commanded_peer(version_then_ack, timeout_s=ACK_TIMEOUT_S, retries=1) as (_, req, _, _):
            msg = await req.request_message(1, 148, "AUTOPILOT_VERSION")
            assert msg.uid == 0xABCDEF

    run(body())


def test_command_int_is_answered():
    async def body():
        async with rig(lambda m: [dialect.MAV_RESULT_ACCEPTED]) as (_link, req, _peer, seen):
            ack = await req.command_int(1, 192, 6, (0, 0, 0, 0), x=473977420, y=85455940, z=50.0)
            assert ack.result == 0
            assert seen[0].get_type() == "COMMAND_INT" and seen[0].x == 473977420

    run(body())
