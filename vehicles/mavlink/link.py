"""The GCS's MAVLink 2 link: UDP sockets, serial lines and TCP clients, many vehicles, one endpoint.

pymavlink's codec only (``mavutil``'s transports block); each vehicle's address is learnt from its own
packets and keyed by sysid, so many share a port without crosstalk, and a second address speaking for
a known sysid is dropped and warned about, never a silent takeover.  Signing is decided on the raw
frame before anything else sees it; bad input is dropped and counted, never raised; memory and log
volume are bounded whatever a peer sends.  A vehicle heard on several links is one vehicle with
several routes (duplicates dropped, commands over the best live route).  The reasons, rule by rule,
are in docs/architecture.md ("The link").
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections import OrderedDict
from collections.abc import Callable
from types import ModuleType
from typing import Any, Protocol

from vehicles.mavlink.dedup import DuplicateFilter, frame_key
from vehicles.mavlink.fastdecode import FastDecoder
from vehicles.mavlink.hostport import Address
from vehicles.mavlink.link_stats import LinkStats
from vehicles.mavlink.lograte import LogLimiter
from vehicles.mavlink.routes import Peer, Route
from vehicles.mavlink.signing import Signing, Verdict, redact
from vehicles.mavlink.transports import LinkSocket, StreamProtocol, TcpClient, Wire

log = logging.getLogger("gcs.link")

Handler = Callable[[Any], None]

HIJACK_WARN_INTERVAL_S = 10.0
MAX_PARSERS = 1024  # per-address decoders kept; a spray from many source ports cannot grow memory
MAX_UNKNOWN_LOGGED = 64  # distinct unknown message ids named in the log; the rest only counted
UNKNOWN_TLOG_PER_S = 50.0  # unknown frames written to the tlog per second at most
ConflictHandler = Callable[[int, "Address", "Address", bool], None]
_COUNTER = {
    v: v.value for v in Verdict
}  # the LinkStats counter of each verdict (Enum.value is slow per frame)


class Recorder(Protocol):
    """Where raw frames go (the .tlog writer)."""

    def write(self, frame: bytes) -> None: ...


def frame_seq(frame: bytes) -> int:
    return frame[4] if frame[0] == 0xFD else frame[2]


def frame_compid(frame: bytes) -> int:
    return frame[6] if frame[0] == 0xFD else frame[4]


RECEIVE_BUFFER = 4 * 2**20
"""Bytes of kernel buffer for the GCS's UDP socket.  The default (~208 kB) holds about 200 datagrams
(the kernel counts ~1 kB per small datagram): 80 ms of a 50-vehicle fleet, so a busy 2-core machine
that deschedules the GCS that long dropped a third of the frames (bench/bench_serve.py).  Linux
caps it at net.core.rmem_max (4 MB here); less is taken silently."""


def grow_receive_buffer(sock: Any) -> None:
    """Ask for :data:`RECEIVE_BUFFER` on ``sock`` (best effort: the kernel may give less)."""
    if sock is None:
        return
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
    except OSError as exc:
        log.warning("could not grow the UDP receive buffer: %s", exc)


def open_dialect(dialect: ModuleType | None = None) -> ModuleType:
    """The dialect module: the project dialect when it can be built, else pymavlink's common v2.0."""
    if dialect is not None:
        return dialect
    try:
        from vehicles.mavlink.dialect import load  # type: ignore[attr-defined]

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
        signing: Signing | None = None,
        fast_decode: bool = True,
    ) -> None:
        self.dialect = dialect
        # Whole known MAVLink 2 frames skip pymavlink's generic parser (fastdecode.py); the rest takes it.
        self._fast = FastDecoder(dialect) if fast_decode else None
        self.sysid, self.compid = sysid, compid
        self.link_timeout_s = link_timeout_s
        self.recorder = recorder
        self.clock = clock
        self.signing = signing if signing is not None else Signing(None)
        self.stats = LinkStats(signing_enabled=self.signing.enabled)
        self.peers: dict[int, Peer] = {}
        self.on_conflict: ConflictHandler = lambda sysid, owner, other, moved: None
        # The mission's vehicles, when named: others' frames share the untrusted tlog budget and get no HEARTBEAT.
        self.mission_sysids: set[int] | None = None
        self._encoder = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signing.attach(self._encoder)
        self._unsigned_handlers: list[Handler] = []
        self._limiter = LogLimiter(HIJACK_WARN_INTERVAL_S, clock=clock)
        self._unknown_tokens = UNKNOWN_TLOG_PER_S
        self._unknown_refill = clock()
        self._parsers: OrderedDict[tuple[str, Address], Any] = OrderedDict()
        self._stream_parsers: dict[str, Any] = {}
        self._handlers: list[Handler] = []
        self._sysid_handlers: dict[int, list[Handler]] = {}
        self._wires: dict[str, Wire] = {}  # link name -> its way out, in the order opened
        self._udp_names: list[str] = []
        self.dedup = DuplicateFilter()
        self._hijack_warned: dict[int, float] = {}
        self._unknown_logged: set[str] = set()
        self.other_stations: dict[int, str] = {}  # compid -> link: stations that share our sysid

    # ------------------------------------------------------------ lifecycle
    async def open(self, host: str = "127.0.0.1", port: int = 14550) -> Address:
        """Listen on one more UDP socket (``gcs serve --udp``, repeatable); returns its address."""
        loop = asyncio.get_running_loop()
        proto = LinkSocket(self, "")
        transport, _ = await loop.create_datagram_endpoint(lambda: proto, local_addr=(host, port))
        grow_receive_buffer(transport.get_extra_info("socket"))
        bound = transport.get_extra_info("sockname")[:2]
        proto.name = f"udp {bound[0]}:{bound[1]}"
        self._wires[proto.name] = proto
        self._udp_names.append(proto.name)
        return bound[0], bound[1]

    async def open_serial(self, device: str, baud: int = 57600, max_backlog_s: float = 0.5) -> str:
        """Open a serial line (a telemetry radio, ``gcs serve --serial DEVICE[:BAUD]``); returns the link's name.

        Frames that would wait longer than ``max_backlog_s`` in the output buffer are dropped and
        counted: a setpoint that arrives a second late is worse than one that does not arrive.
        """
        import serial_asyncio_fast  # the serial transport, only when a serial link is asked for

        loop = asyncio.get_running_loop()
        name = f"serial {device}"
        backlog = max(256, int(baud / 10 * max_backlog_s))
        _, proto = await serial_asyncio_fast.create_serial_connection(
            loop, lambda: StreamProtocol(self, name, backlog), device, baudrate=baud
        )
        self._wires[name] = proto
        return name

    def open_tcp(self, host: str, port: int) -> str:
        """A TCP client link (``gcs serve --tcp HOST:PORT``), connecting in the background and again after
        every drop (:class:`vehicles.mavlink.transports.TcpClient`); returns the link's name."""
        client = TcpClient(self, host, port)
        self._wires[client.name] = client
        client.start()
        return client.name

    def stream_restarted(self, link: str) -> None:
        """A stream link connected afresh: what the old connection left half-parsed is dropped."""
        self._stream_parsers.pop(link, None)

    @property
    def local_address(self) -> Address:
        """The first UDP socket's address."""
        assert self._udp_names, "link not open"
        transport = self._wires[self._udp_names[0]].transport  # type: ignore[attr-defined]
        host, port = transport.get_extra_info("sockname")[:2]
        return host, port

    @property
    def links(self) -> list[str]:
        return list(self._wires)

    def close(self) -> None:
        self.signing.save()
        for wire in self._wires.values():
            wire.close()
        self._wires.clear()
        self._udp_names.clear()

    def add_handler(self, handler: Handler, unsigned: bool = False, sysid: int | None = None) -> None:
        """``handler(msg)`` for every accepted message; ``unsigned=True``: also the allow-listed unsigned ones.

        ``sysid``: only that system's messages, after the handlers of all (a mission transfer per
        vehicle: 200 of them at start-up would otherwise each see every vehicle's messages).
        """
        if sysid is not None:
            self._sysid_handlers.setdefault(sysid, []).append(handler)
            return
        self._handlers.append(handler)
        if unsigned:
            self._unsigned_handlers.append(handler)

    def remove_handler(self, handler: Handler) -> None:
        for table in (self._handlers, self._unsigned_handlers, *self._sysid_handlers.values()):
            if handler in table:
                table.remove(handler)
        for sysid in [s for s, table in self._sysid_handlers.items() if not table]:
            del self._sysid_handlers[sysid]

    # -------------------------------------------------------------- receive
    def _new_parser(self) -> Any:
        p = self.dialect.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        p.robust_parsing = True
        return p

    def _parser(self, addr: Address, link: str = "") -> Any:
        p = self._parsers.get((link, addr))
        if p is None:
            p = self._parsers[(link, addr)] = self._new_parser()
            while len(self._parsers) > MAX_PARSERS:
                self._parsers.popitem(last=False)
            if len(self._hijack_warned) > MAX_PARSERS:
                self._hijack_warned.clear()
        return p

    def on_stream(self, data: bytes, link: str) -> None:
        """Bytes from a serial line: a stream, so a frame may span two reads (the parser keeps the rest)."""
        st = self.stats
        st.rx_bytes += len(data)
        parser = self._stream_parsers.get(link)
        if parser is None:
            parser = self._stream_parsers[link] = self._new_parser()
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - as for datagrams: never let a peer raise into the loop
            msgs = []
            st.dropped_bad += 1
        now = self.clock()
        for msg in msgs:
            self._on_message(msg, None, now, link)

    def on_datagram(self, data: bytes, addr: Address, link: str = "") -> None:
        st = self.stats
        st.rx_datagrams += 1
        st.rx_bytes += len(data)
        link = link or (self._udp_names[0] if self._udp_names else "udp")
        parser = self._parser(addr, link)
        msgs = self._fast.decode(data) if self._fast is not None else None
        if msgs is not None:
            now = self.clock()
            for msg in msgs:
                self._on_message(msg, addr, now, link)
            return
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
            self._on_message(msg, addr, now, link)

    def _on_message(self, msg: Any, addr: Address | None, now: float, link: str = "udp") -> None:
        st = self.stats
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            st.dropped_bad += 1
            return
        frame = bytes(msg.get_msgbuf())
        sysid = msg.get_srcSystem()
        if mtype.startswith("UNKNOWN") and len(frame) >= 6:  # pymavlink leaves its header empty
            sysid = frame[5] if frame[0] == 0xFD else frame[3]
        if sysid == self.sysid or sysid == 0:
            st.dropped_own += 1
            if mtype == "HEARTBEAT" and sysid == self.sysid and frame_compid(frame) != self.compid:
                self._same_sysid_station(frame_compid(frame), link)
            return
        key = frame_key(frame)
        first_link = self.dedup.seen(key, now) if key is not None else None
        # With signing, an identical frame on the *same* link is a replay, for the signature check to count.
        if first_link is not None and not (self.signing.enabled and first_link == link):
            # The copy of a frame already taken, from another link (or the same one twice): it only
            # tells that this route is alive -- and, with signing, only on a route already known.
            route = self._route(sysid, link, addr)
            if route is None and not self.signing.enabled:
                if not self._accept_address(sysid, addr, now, link):
                    st.dropped_hijack += 1  # a copy from an address that does not own the sysid: a conflict
                    return
                route = self._route(sysid, link, addr)
            st.duplicates_dropped += 1
            if route is not None:
                route.heard(frame_seq(frame), frame_compid(frame), now)
            return
        verdict = self.signing.check(frame)
        name = _COUNTER[verdict]
        setattr(st, name, getattr(st, name) + 1)
        if verdict is Verdict.UNVERIFIED and frame[0] == 0xFD and frame[2] & 0x01:
            st.unverified_signed += 1
            if st.unverified_signed == 1:
                log.warning(
                    "sysid %d sends signed frames but this GCS has no key: nothing is verified "
                    "(gcs serve --signing-key)",
                    sysid,
                )
        if not verdict.accepted:
            return  # counted by kind; no address learnt, no handler, no tlog
        if verdict is Verdict.UNSIGNED_ALLOWED:
            # The narrow exception: recorded (within the budget) and handed to the handlers that asked
            # for it -- never to the state, never teaching or disputing an address.
            self._record(frame, True, now)
            self._dispatch(self._unsigned_handlers, msg, mtype, sysid)
            return
        if not self._accept_address(sysid, addr, now, link):
            st.dropped_hijack += 1
            return
        if key is not None:
            self.dedup.add(key, now, link)
        route = self._route(sysid, link, addr)
        if route is not None:
            route.heard(frame_seq(frame), frame_compid(frame), now)
        st.rx_messages += 1
        st.per_sysid_rx[sysid] = st.per_sysid_rx.get(sysid, 0) + 1
        unknown = mtype.startswith("UNKNOWN")
        self._record(
            frame, unknown or (self.mission_sysids is not None and sysid not in self.mission_sysids), now
        )
        if unknown:
            st.unknown_messages += 1
            if mtype in self._unknown_logged:
                return
            if len(self._unknown_logged) >= MAX_UNKNOWN_LOGGED:
                st.unknown_ids_unlogged += 1
                return
            self._unknown_logged.add(mtype)
            log.info("message %s not in the dialect; ignored from now on", mtype)
            return
        self._dispatch(self._handlers, msg, mtype, sysid)
        own = self._sysid_handlers.get(sysid)
        if own:
            self._dispatch(own, msg, mtype, sysid)

    def _same_sysid_station(self, compid: int, link: str) -> None:
        """Another station speaks as our sysid (MAVProxy and most GCSs default to 255): warned once per component.

        The vehicles cannot tell its HEARTBEATs from ours, so their GCS failsafe (ArduPilot SYSID_MYGCS,
        PX4's data-link loss) is kept alive by it: should this GCS die, they would not notice."""
        if compid in self.other_stations:
            return
        self.other_stations[compid] = link
        log.warning(
            "another station speaks as sysid %d (component %d, on %s): a forwarder or second GCS; the "
            "vehicles' GCS failsafe counts its heartbeats as ours, so they would not notice this GCS dying "
            "-- give it another sysid, or set [gcs] sysid (and the vehicles' SYSID_MYGCS) apart",
            self.sysid,
            compid,
            link,
        )

    def _dispatch(self, handlers: list[Handler], msg: Any, mtype: str, sysid: int) -> None:
        st = self.stats
        for handler in list(handlers):
            try:
                handler(msg)
            except Exception:
                st.handler_errors += 1
                if self._limiter.allow(("handler", id(handler), mtype)):
                    log.exception("handler %r failed on %s from sysid %d", handler, mtype, sysid)
                else:
                    st.log_lines_suppressed += 1

    def _record(self, frame: bytes, untrusted: bool, now: float) -> None:
        """Into the tlog, except SETUP_SIGNING (the key in clear) and unknown or unsigned frames past their budget."""
        if self.recorder is None:
            return
        if redact(frame):
            self.stats.redacted += 1
            return
        if untrusted:
            self._unknown_tokens = min(
                UNKNOWN_TLOG_PER_S, self._unknown_tokens + (now - self._unknown_refill) * UNKNOWN_TLOG_PER_S
            )
            self._unknown_refill = now
            if self._unknown_tokens < 1.0:
                self.stats.tlog_unknown_skipped += 1
                return
            self._unknown_tokens -= 1.0
        self.recorder.write(frame)

    def _route(self, sysid: int, link: str, addr: Address | None) -> Route | None:
        peer = self.peers.get(sysid)
        route = peer.routes.get(link) if peer is not None else None
        return route if route is not None and route.address == addr else None

    def _accept_address(self, sysid: int, addr: Address | None, now: float, link: str = "") -> bool:
        """Whether ``addr`` may speak for ``sysid`` on ``link``; only verified frames (or, without a key,
        any) get here."""
        link = link or (self._udp_names[0] if self._udp_names else "udp")
        peer = self.peers.get(sysid)
        if peer is None:
            self.peers[sysid] = Peer.on(link, addr, now)
            log.info("sysid %d heard on %s%s", sysid, link, f" from {addr[0]}:{addr[1]}" if addr else "")
            return True
        route = peer.routes.get(link)
        if route is None:
            peer.routes[link] = Route(link, addr, now)
            log.info("sysid %d also heard on %s%s", sysid, link, f" from {addr[0]}:{addr[1]}" if addr else "")
            return True
        if route.address == addr:
            route.last_heard = now
            return True
        if now - route.last_heard > self.link_timeout_s:
            log.warning(
                "sysid %d moved from %s:%d to %s:%d after %.1f s of silence",
                sysid,
                *route.address,
                *addr,
                now - route.last_heard,
            )
            old = route.address
            peer.routes[link] = Route(link, addr, now)
            self._notify_conflict(sysid, old, addr, True)
            return True
        key = sysid  # one warning per sysid and interval, however many addresses the intruder uses
        last = self._hijack_warned.get(key)
        if last is None or now - last > HIJACK_WARN_INTERVAL_S:
            self._hijack_warned[key] = now
            self.stats.hijack_warnings += 1
            log.warning(
                "SYSID CONFLICT: sysid %d speaks from %s:%d while %s:%d owns it; packets from the newcomer dropped",
                sysid,
                *addr,
                *route.address,
            )
            self._notify_conflict(sysid, route.address, addr, False)
        return False

    def _notify_conflict(self, sysid: int, owner: Address, other: Address, moved: bool) -> None:
        try:
            self.on_conflict(sysid, owner, other, moved)
        except Exception:
            log.exception("conflict handler failed (ignored)")

    # ----------------------------------------------------------------- send
    def encode(self, msg: Any) -> bytes:
        """Pack with our sysid/compid and the next sequence number."""
        enc = self._encoder
        self.signing.prepare(enc)
        buf = msg.pack(enc)
        enc.seq = (enc.seq + 1) % 256
        return bytes(buf)

    def send(self, sysid: int, msg: Any) -> bool:
        """Send ``msg`` over ``sysid``'s best route; False when it was never heard."""
        peer = self.peers.get(sysid)
        if peer is None or not self._wires:
            self.stats.tx_no_address += 1
            return False
        route = peer.best(self.clock(), self.route_timeout_s, getattr(msg, "target_component", 0))
        self._write(self.encode(msg), route.link, route.address)
        return True

    def send_raw(self, sysid: int, frame: bytes) -> bool:
        """Send already-packed MAVLink bytes (another MAVLink stack's, e.g. MAVSDK's) to ``sysid``'s address;
        ``sysid`` 0 sends them to every vehicle heard.  False when there is nobody to send to."""
        if not self._wires:
            return False
        now = self.clock()
        if sysid == 0:
            for peer in self.peers.values():
                route = peer.best(now, self.route_timeout_s)
                self._write(frame, route.link, route.address)
            return bool(self.peers)
        peer = self.peers.get(sysid)
        if peer is None:
            self.stats.tx_no_address += 1
            return False
        route = peer.best(now, self.route_timeout_s)
        self._write(frame, route.link, route.address)
        return True

    def broadcast(self, msg: Any) -> int:
        """One encoding of ``msg`` over every live route of every vehicle of the mission (our HEARTBEAT);
        recorded once."""
        if not self._wires or not self.peers:
            return 0
        buf = self.encode(msg)
        now = self.clock()
        peers = [p for s, p in self.peers.items() if self.mission_sysids is None or s in self.mission_sysids]
        first = True
        for peer in peers:
            for route in peer.live(now, self.route_timeout_s) or [peer.best(now, self.route_timeout_s)]:
                self._write(buf, route.link, route.address, record=first)
                first = False
        return len(peers)

    def _write(self, buf: bytes, link: str, address: Address | None, record: bool = True) -> None:
        wire = self._wires.get(link)
        if wire is None:
            return
        wire.write(buf, address)
        self.stats.tx_messages += 1
        if self.recorder is not None and record:
            if redact(buf):
                self.stats.redacted += 1
            else:
                self.recorder.write(buf)

    # ---------------------------------------------------------------- routes
    @property
    def route_timeout_s(self) -> float:
        """A route unheard for this long is not used while another is live (a third of the link timeout)."""
        return self.link_timeout_s / 3

    def check_routes(self) -> list[tuple[int, str, bool]]:
        """Warn once when a route falls silent while the vehicle is still heard elsewhere, and when it is back.

        Returns the changes as (sysid, link, silent).  Called by the watchdog; not a link loss.
        """
        now = self.clock()
        changes = []
        for sysid, peer in self.peers.items():
            if len(peer.routes) < 2:
                continue
            for route in peer.routes.values():
                silent = now - route.last_heard > self.route_timeout_s
                if silent == route.silent:
                    continue
                route.silent = silent
                changes.append((sysid, route.link, silent))
                if silent and now - peer.last_heard <= self.route_timeout_s:
                    self.stats.route_losses += 1
                    log.warning(
                        "sysid %d: %s silent for %.1f s; still heard on %s",
                        sysid,
                        route.link,
                        now - route.last_heard,
                        peer.best(now, self.route_timeout_s).link,
                    )
                elif not silent:
                    log.info("sysid %d: %s heard again", sysid, route.link)
        return changes

    def routes_of(self, sysid: int) -> list[dict[str, Any]]:
        """Every route of ``sysid``: link, live, estimated loss and seconds since heard (status, MQTT, summary)."""
        peer = self.peers.get(sysid)
        if peer is None:
            return []
        now = self.clock()
        best = peer.best(now, self.route_timeout_s)
        return [
            {
                "link": r.link,
                "live": now - r.last_heard <= self.route_timeout_s,
                "best": r is best,
                "loss": round(r.loss, 3),
                "last_heard_s": round(now - r.last_heard, 3),
                "components": sorted(r.components),
            }
            for r in peer.routes.values()
        ]

    # ------------------------------------------------------------- heartbeat
    def heartbeat_message(self) -> Any:
        d = self.dialect
        return d.MAVLink_heartbeat_message(
            d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3
        )

    async def heartbeat_loop(self, period: Callable[[], float] = lambda: 1.0) -> None:
        """Our HEARTBEAT (MAV_TYPE_GCS) to every vehicle, forever; vehicles' data-link failsafe watches it.

        ``period`` is asked every time (wall seconds), so the rate follows the vehicles' clock: an
        emulator at ``--speedup 10`` counts its COM_DL_LOSS_T in its own seconds.
        """
        while True:
            self.broadcast(self.heartbeat_message())
            await asyncio.sleep(period())
