"""One UDP socket, many vehicles: the GCS's MAVLink 2 link.

Why it looks like this:

* ``mavutil``'s transports block and poll; inside an event loop we use an asyncio datagram
  endpoint and pymavlink's *codec* only (``MAVLink`` objects, ``parse_buffer``).
* ``mavutil``'s ``udpin`` sends every packet to every peer it has heard.  Here each vehicle's
  address is learnt from its own packets, keyed by sysid, and its traffic goes to that address
  only -- many vehicles share the port without crosstalk.
* A second address speaking with a sysid we already know is *not* allowed to take the vehicle
  over silently (skybrush's open TODO, QGroundControl #14812): its packets are dropped, counted and
  warned about.  The owner changes only after the owner itself has been silent for the link
  timeout (a vehicle that rebooted onto another port).
* Bad input never raises into the loop: garbage, wrong-CRC and truncated frames are dropped and
  counted; a handler that raises is logged and counted, and the next handler still runs.

The link knows nothing about vehicles beyond their sysid and address; state, commands and the
mission subscribe with :meth:`MavLink.add_handler`.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Protocol

log = logging.getLogger("gcs.link")

Address = tuple[str, int]
Handler = Callable[[Any], None]

HIJACK_WARN_INTERVAL_S = 10.0
MAX_PARSERS = 1024  # per-address decoders kept; a spray from many source ports cannot grow memory


class Recorder(Protocol):
    """Where raw frames go (the .tlog writer)."""

    def write(self, frame: bytes) -> None: ...


@dataclass
class LinkStats:
    """Counters the status view, the bench and the tests read."""

    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_bytes: int = 0
    dropped_bad: int = 0  # garbage, bad CRC, truncated frames
    dropped_hijack: int = 0  # same sysid from a second address
    dropped_own: int = 0  # echoes of our own sysid
    unknown_messages: int = 0  # well-formed but not in the dialect
    handler_errors: int = 0
    tx_messages: int = 0
    tx_no_address: int = 0  # sends to a sysid never heard
    hijack_warnings: int = 0
    per_sysid_rx: dict[int, int] = field(default_factory=dict)


@dataclass
class Peer:
    address: Address
    last_heard: float


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: MavLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.link._on_datagram(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable after a vehicle died: expected, the watchdog reports the loss.
        log.debug("udp error: %s", exc)


def open_dialect(dialect: ModuleType | None = None) -> ModuleType:
    """The dialect module: the project dialect when it can be built, else pymavlink's common v2.0."""
    if dialect is not None:
        return dialect
    try:
        from vehicles.dialect import load  # type: ignore[attr-defined]

        return load()
    except ImportError:
        from pymavlink.dialects.v20 import common

        return common


class MavLink:
    """A MAVLink 2 endpoint on one UDP socket; see the module docstring."""

    def __init__(
        self,
        dialect: ModuleType,
        sysid: int = 255,
        compid: int = 190,
        link_timeout_s: float = 3.0,
        recorder: Recorder | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.dialect = dialect
        self.sysid, self.compid = sysid, compid
        self.link_timeout_s = link_timeout_s
        self.recorder = recorder
        self.clock = clock
        self.stats = LinkStats()
        self.peers: dict[int, Peer] = {}
        self._encoder = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._parsers: OrderedDict[Address, Any] = OrderedDict()
        self._handlers: list[Handler] = []
        self._transport: asyncio.DatagramTransport | None = None
        self._hijack_warned: dict[tuple[int, Address], float] = {}
        self._unknown_logged: set[str] = set()

    # ------------------------------------------------------------ lifecycle
    async def open(self, host: str = "127.0.0.1", port: int = 14550) -> Address:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self), local_addr=(host, port))
        self._transport = transport  # type: ignore[assignment]
        return self.local_address

    @property
    def local_address(self) -> Address:
        assert self._transport is not None, "link not open"
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def add_handler(self, handler: Handler) -> None:
        self._handlers.append(handler)

    def remove_handler(self, handler: Handler) -> None:
        if handler in self._handlers:
            self._handlers.remove(handler)

    # -------------------------------------------------------------- receive
    def _parser(self, addr: Address) -> Any:
        p = self._parsers.get(addr)
        if p is None:
            p = self.dialect.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
            p.robust_parsing = True
            self._parsers[addr] = p
            while len(self._parsers) > MAX_PARSERS:
                self._parsers.popitem(last=False)
            if len(self._hijack_warned) > MAX_PARSERS:
                self._hijack_warned.clear()
        return p

    def _on_datagram(self, data: bytes, addr: Address) -> None:
        st = self.stats
        st.rx_datagrams += 1
        st.rx_bytes += len(data)
        parser = self._parser(addr)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises on some malformed frames even when robust
            msgs = []
            st.dropped_bad += 1
        if parser.buf_len() > 0:
            # A datagram carries whole frames; leftover bytes are a truncated frame.  Drop them
            # so they cannot swallow the start of the next datagram.
            st.dropped_bad += 1
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = self.dialect.HEADER_LEN_V1 + 2
        now = self.clock()
        for msg in msgs:
            self._on_message(msg, addr, now)

    def _on_message(self, msg: Any, addr: Address, now: float) -> None:
        st = self.stats
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            st.dropped_bad += 1
            return
        sysid = msg.get_srcSystem()
        if sysid == self.sysid or sysid == 0:
            st.dropped_own += 1
            return
        if not self._accept_address(sysid, addr, now):
            st.dropped_hijack += 1
            return
        st.rx_messages += 1
        st.per_sysid_rx[sysid] = st.per_sysid_rx.get(sysid, 0) + 1
        if self.recorder is not None:
            self.recorder.write(bytes(msg.get_msgbuf()))
        if mtype.startswith("UNKNOWN"):
            st.unknown_messages += 1
            if mtype not in self._unknown_logged:
                self._unknown_logged.add(mtype)
                log.info("message %s not in the dialect; ignored from now on", mtype)
            return
        for handler in list(self._handlers):
            try:
                handler(msg)
            except Exception:
                st.handler_errors += 1
                log.exception("handler %r failed on %s from sysid %d", handler, mtype, sysid)

    def _accept_address(self, sysid: int, addr: Address, now: float) -> bool:
        peer = self.peers.get(sysid)
        if peer is None:
            self.peers[sysid] = Peer(addr, now)
            log.info("sysid %d heard from %s:%d", sysid, *addr)
            return True
        if peer.address == addr:
            peer.last_heard = now
            return True
        if now - peer.last_heard > self.link_timeout_s:
            log.warning("sysid %d moved from %s:%d to %s:%d after %.1f s of silence", sysid, *peer.address, *addr,
                        now - peer.last_heard)
            self.peers[sysid] = Peer(addr, now)
            return True
        key = (sysid, addr)
        last = self._hijack_warned.get(key)
        if last is None or now - last > HIJACK_WARN_INTERVAL_S:
            self._hijack_warned[key] = now
            self.stats.hijack_warnings += 1
            log.warning(
                "SYSID CONFLICT: sysid %d speaks from %s:%d while %s:%d owns it; packets from the newcomer dropped",
                sysid, *addr, *peer.address,
            )
        return False

    # ----------------------------------------------------------------- send
    def encode(self, msg: Any) -> bytes:
        """Pack with our sysid/compid and the next sequence number."""
        enc = self._encoder
        buf = msg.pack(enc)
        enc.seq = (enc.seq + 1) % 256
        return bytes(buf)

    def send(self, sysid: int, msg: Any) -> bool:
        """Send ``msg`` to the address learnt for ``sysid``; False when it was never heard."""
        peer = self.peers.get(sysid)
        if peer is None or self._transport is None:
            self.stats.tx_no_address += 1
            return False
        self._send_to(self.encode(msg), peer.address)
        return True

    def send_raw(self, sysid: int, frame: bytes) -> bool:
        """Send already-packed MAVLink bytes (another MAVLink stack's, e.g. MAVSDK's) to ``sysid``'s address;
        ``sysid`` 0 sends them to every vehicle heard.  False when there is nobody to send to."""
        if self._transport is None:
            return False
        if sysid == 0:
            for peer in self.peers.values():
                self._send_to(frame, peer.address)
            return bool(self.peers)
        peer = self.peers.get(sysid)
        if peer is None:
            self.stats.tx_no_address += 1
            return False
        self._send_to(frame, peer.address)
        return True

    def send_to(self, msg: Any, address: Address) -> None:
        self._send_to(self.encode(msg), address)

    def broadcast(self, msg: Any) -> int:
        """Send one encoding of ``msg`` to every known vehicle (used for our HEARTBEAT)."""
        if self._transport is None or not self.peers:
            return 0
        buf = self.encode(msg)
        for peer in self.peers.values():
            self._send_to(buf, peer.address)
        return len(self.peers)

    def _send_to(self, buf: bytes, address: Address) -> None:
        if self._transport is None:
            return
        self._transport.sendto(buf, address)
        self.stats.tx_messages += 1
        if self.recorder is not None:
            self.recorder.write(buf)

    # ------------------------------------------------------------- heartbeat
    def heartbeat_message(self) -> Any:
        d = self.dialect
        return d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3)

    async def heartbeat_loop(self, period: Callable[[], float] = lambda: 1.0) -> None:
        """Our HEARTBEAT (MAV_TYPE_GCS) to every vehicle, forever; vehicles' data-link failsafe watches it.

        ``period`` is asked every time (wall seconds), so the rate follows the vehicles' clock: an
        emulator at ``--speedup 10`` counts its COM_DL_LOSS_T in its own seconds.
        """
        while True:
            self.broadcast(self.heartbeat_message())
            await asyncio.sleep(period())
