"""The link's ways out and in: UDP sockets, serial lines and TCP clients, behind one small interface.

Each hands what it receives to the link (``on_datagram`` for a datagram, ``on_stream`` for bytes of
a stream) and writes what the link gives it.  The streams (a serial line, a TCP client) drop a frame
rather than let it wait longer than their backlog allows (a late setpoint is worse than a lost one).
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
from collections.abc import Callable
from typing import Any, Protocol

from vehicles.mavlink.hostport import Address

log = logging.getLogger("gcs.link")


class Receiver(Protocol):
    """What a transport hands its input to (:class:`vehicles.mavlink.link.MavLink`)."""

    stats: Any

    def on_datagram(self, data: bytes, addr: Address, link: str = "") -> None: ...

    def on_stream(self, data: bytes, link: str) -> None: ...

    def stream_restarted(self, link: str) -> None: ...


class Wire(Protocol):
    """A link's way out: a UDP socket (to an address) or a serial line (address ignored)."""

    def write(self, buf: bytes, address: Address | None) -> None: ...

    def close(self) -> None: ...


class UdpEndpoint(asyncio.DatagramProtocol):
    """A UDP socket that hands each datagram to ``on_datagram(data, (host, port))`` and writes to an address.

    The one UDP protocol of the ground side: the link's socket and the forwarder's monitor sockets.
    """

    def __init__(self, on_datagram: Callable[[bytes, Address], None]) -> None:
        self.on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.on_datagram(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable after a vehicle died: expected, the watchdog reports the loss.
        log.debug("udp error: %s", exc)

    def write(self, buf: bytes, address: Address | None) -> None:
        if self.transport is not None and address is not None:
            self.transport.sendto(buf, address)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


DRAIN_MAX = 64  # datagrams read per wakeup at most (~2 ms): a flood cannot keep the loop from its timers
COALESCE_S = 0.002  # after a wakeup that emptied the socket, the next is at least this much later


class LinkSocket(UdpEndpoint):
    """The link's UDP socket: each datagram to ``link.on_datagram``, tagged with the link's name.

    Why it drains and coalesces: asyncio reads one datagram per wakeup of the loop, and at 200
    vehicles (10 000 datagrams/s) the wakeup itself -- epoll, the loop's turn, a syscall per
    datagram -- cost as much as decoding.  So each wakeup reads every datagram already queued
    (:data:`DRAIN_MAX` at most), and once the socket is empty reading pauses for
    :data:`COALESCE_S`: a busy link is read in batches at most ~500 times a second, a datagram
    waits 2 ms at most before it is read, and an idle link costs nothing.  The kernel buffer
    (``vehicles.mavlink.link.RECEIVE_BUFFER``) holds far more than 2 ms of any fleet.
    """

    def __init__(self, link: Receiver, name: str) -> None:
        super().__init__(self._to_link)
        self.link, self.name = link, name
        self._raw: socket.socket | None = None
        self._paused = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        sock = transport.get_extra_info("socket")
        if sock is not None:  # our own handle on the same socket (asyncio's wrapper does not read)
            self._raw = socket.socket(fileno=os.dup(sock.fileno()))
            self._raw.setblocking(False)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.on_datagram(data, (addr[0], addr[1]))
        raw = self._raw
        if raw is None:
            return
        for _ in range(DRAIN_MAX):
            try:
                data, addr = raw.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self.error_received(exc)
                break
            self.on_datagram(data, (addr[0], addr[1]))
        else:
            return  # still more queued: the loop comes back at once, after its other work
        t = self.transport
        if COALESCE_S > 0 and t is not None and not t.is_closing() and not self._paused:
            self._paused = True
            t.pause_reading()  # type: ignore[attr-defined]
            asyncio.get_running_loop().call_later(COALESCE_S, self._resume)

    def _resume(self) -> None:
        self._paused = False
        t = self.transport
        if t is not None and not t.is_closing():
            t.resume_reading()  # type: ignore[attr-defined]

    def connection_lost(self, exc: Exception | None) -> None:
        self._close_raw()

    def close(self) -> None:
        super().close()
        self._close_raw()

    def _close_raw(self) -> None:
        if self._raw is not None:
            self._raw.close()
            self._raw = None

    def _to_link(self, data: bytes, addr: Address) -> None:
        # the name is read per datagram: the link names the socket only once it is bound (port 0 -> its port)
        self.link.on_datagram(data, addr, self.name)


class StreamProtocol(asyncio.Protocol):
    """A byte stream (a serial line, a TCP connection), framed by the link's stream parser.

    Writes that would wait longer than ``max_backlog`` bytes allow are dropped and counted: a setpoint
    that arrives a second late is worse than one that does not arrive.
    """

    def __init__(self, link: Receiver, name: str, max_backlog: int) -> None:
        self.link, self.name, self.max_backlog = link, name, max_backlog
        self.transport: asyncio.WriteTransport | None = None
        self.closed = asyncio.get_running_loop().create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def data_received(self, data: bytes) -> None:
        self.link.on_stream(data, self.name)

    def connection_lost(self, exc: Exception | None) -> None:
        log.warning("%s closed%s", self.name, f": {exc}" if exc else "")
        self.transport = None
        if not self.closed.done():
            self.closed.set_result(None)

    def write(self, buf: bytes, address: Address | None) -> None:
        """Queue ``buf``; a line that cannot keep up drops what would wait longer than its backlog allows."""
        t = self.transport
        if t is None or t.is_closing():
            return
        if t.get_write_buffer_size() + len(buf) > self.max_backlog:
            self.link.stats.tx_dropped_backlog += 1
            return
        t.write(buf)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


TCP_RETRY_S = (0.5, 1.0, 2.0, 5.0)  # waits between connection attempts: quick at first, then every 5 s
TCP_BACKLOG = 64 * 1024  # bytes queued towards a TCP peer before frames are dropped (~0.5 s of a busy link)


class TcpClient:
    """A TCP client link (``gcs serve --tcp HOST:PORT``): connects, and connects again after every drop.

    What QGroundControl and MAVProxy do with an ArduPilot SITL's port 5760 or a companion's router: the
    peer is the server, we are the client.  Until connected (or while reconnecting) what is written is
    dropped and counted (``tx_dropped_disconnected``); the vehicle's silence meanwhile is the watchdog's
    to judge, exactly as for a radio that fades.  Each new connection gets a fresh stream parser, so a
    frame torn by the drop cannot swallow the first frame of the next connection.
    """

    def __init__(
        self, link: Receiver, host: str, port: int, retry_s: tuple[float, ...] = TCP_RETRY_S
    ) -> None:
        self.link, self.host, self.port, self.retry_s = link, host, port, retry_s
        self.name = f"tcp {host}:{port}"
        self.connects = 0
        self._proto: StreamProtocol | None = None
        self._task: asyncio.Task | None = None
        self.connected = asyncio.Event()

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run(), name=self.name)

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        failures = 0
        while True:
            try:
                _, proto = await loop.create_connection(
                    lambda: StreamProtocol(self.link, self.name, TCP_BACKLOG), self.host, self.port
                )
            except OSError as exc:
                if failures == 0:
                    log.warning("%s: cannot connect (%s); trying again", self.name, exc.strerror or exc)
                failures += 1
                await asyncio.sleep(self.retry_s[min(failures - 1, len(self.retry_s) - 1)])
                continue
            sock = proto.transport.get_extra_info("socket") if proto.transport is not None else None
            if sock is not None:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # a setpoint is not held for Nagle
            self.link.stream_restarted(self.name)
            self.connects += 1
            log.warning(
                "%s: connected%s", self.name, "" if self.connects == 1 else f" again ({self.connects})"
            )
            failures = 0
            self._proto = proto
            self.connected.set()
            await proto.closed
            self._proto = None
            self.connected.clear()
            self.link.stats.tcp_reconnects += 1
            await asyncio.sleep(self.retry_s[0])

    def write(self, buf: bytes, address: Address | None) -> None:
        proto = self._proto
        if proto is None:
            self.link.stats.tx_dropped_disconnected += 1
            return
        proto.write(buf, address)

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self._proto is not None:
            self._proto.close()
