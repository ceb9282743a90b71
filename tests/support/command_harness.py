"""A GCS link with a command requester, and a vehicle on loopback that answers commands as the test decides.

Why shared: the requester's tests (tests/integration/test_commands.py and test_commands_loss.py) differ
only in how the vehicle answers and in the requester's timing; the rig and its clean-up are written once.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator, Callable

from mav_peer import Peer, settle
from pymavlink.dialects.v20 import common as dialect

from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import Requester


@contextlib.asynccontextmanager
async def commanded_peer(
    answer: Callable[[object], list], sysid: int = 1, **requester: float
) -> AsyncIterator[tuple[MavLink, Requester, Peer, list]]:
    """``(link, req, peer, seen)``: the peer answers each COMMAND_LONG/INT with ``answer(msg)``.

    ``answer`` returns what to send back, in order: an int is a COMMAND_ACK with that MAV_RESULT,
    anything else a message sent as it is (e.g. :func:`autopilot_version` before or after its ACK).
    ``seen`` collects the commands as they arrive; ``requester`` are :class:`Requester`'s keywords.
    The block starts once the link has heard the peer; leaving it closes both.
    """
    link = MavLink(dialect, sysid=255)
    await link.open("127.0.0.1", 0)
    peer = await Peer(sysid).open()
    seen: list = []

    def on_message(m, addr):
        if m.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            seen.append(m)
            for item in answer(m):
                if isinstance(item, int):
                    item = dialect.MAVLink_command_ack_message(m.command, item, 0, 0, 255, 190)
                peer.send(item, addr)

    peer.on_message = on_message
    try:
        peer.heartbeat(link.local_address)
        assert await settle(lambda: sysid in link.peers), f"the link never heard sysid {sysid}"
        yield link, Requester(link, **requester), peer, seen
    finally:
        peer.close(), link.close()


def autopilot_version(uid: int):
    """An AUTOPILOT_VERSION whose only telling field is ``uid`` (what MAV_CMD_REQUEST_MESSAGE 148 asks for)."""
    zeros = [0] * 8
    return dialect.MAVLink_autopilot_version_message(0, 0, 0, 0, 0, zeros, zeros, zeros, 0, 0, uid, [0] * 18)
