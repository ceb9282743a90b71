"""A minimal MAVLink peer for link/command tests: a real UDP socket on 127.0.0.1 with pymavlink's codec.

It is not a mock of the network -- datagrams really cross the loopback interface -- it only stands
in for an autopilot where the test needs to control exactly what comes back.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable, Iterator
from typing import Any

from pymavlink.dialects.v20 import common as dialect
from waiting import until


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, peer: Peer) -> None:
        self.peer = peer

    def datagram_received(self, data: bytes, addr: Any) -> None:
        for m in self.peer.parser.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                continue
            self.peer.received.append(m)
            if self.peer.on_message is not None:
                self.peer.on_message(m, addr)


class Peer:
    def __init__(self, sysid: int, compid: int = 1) -> None:
        self.sysid = sysid
        self.mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = dialect.MAVLink(None)
        self.parser.robust_parsing = True
        self.received: list[Any] = []
        self.on_message: Callable[[Any, Any], None] | None = None
        self.transport: asyncio.DatagramTransport | None = None

    async def open(self) -> Peer:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(
            lambda: _Proto(self), local_addr=("127.0.0.1", 0)
        )
        return self

    @property
    def address(self) -> tuple[str, int]:
        return self.transport.get_extra_info("sockname")[:2]

    def pack(self, msg: Any, mavlink1: bool = False) -> bytes:
        buf = msg.pack(self.mav, force_mavlink1=mavlink1)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def send(self, msg: Any, to: tuple[str, int], mavlink1: bool = False) -> None:
        self.transport.sendto(self.pack(msg, mavlink1), to)

    def send_raw(self, data: bytes, to: tuple[str, int]) -> None:
        self.transport.sendto(data, to)

    def heartbeat(self, to: tuple[str, int]) -> None:
        self.send(dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3), to)

    def types(self) -> list[str]:
        return [m.get_type() for m in self.received]

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


async def settle(cond: Callable[[], bool], timeout: float = 20.0) -> bool:
    """Wait until ``cond()`` holds (bounded by a generous deadline: a busy machine is slow); True if it did.

    The boolean form of :func:`waiting.until`, for ``assert await settle(...)`` in the link tests.
    """
    try:
        await until(cond, "a link-test condition", timeout, poll=0.005)
    except AssertionError:
        return False
    return True


@contextlib.contextmanager
def closing_all(*things: Any) -> Iterator[tuple]:
    """Close each of ``things`` (peers, links, proxies), in order, when the block ends however it ends.

    The one clean-up of the loopback tests: a failed assertion must not leave a socket open for the next test.
    """
    try:
        yield things
    finally:
        for thing in things:
            thing.close()
