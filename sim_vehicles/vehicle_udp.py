"""One vehicle's UDP link: decode every datagram defensively, send to every known address.

Why per-datagram decoding with a reset parser: UDP delivers whole datagrams, so a frame that
ends mid-way is truncated for good; carrying its bytes into the next datagram (as a stream
parser would) would corrupt a good frame.  Each datagram is parsed from a clean state, every
malformed part is dropped and counted by kind, and nothing a peer sends can raise out of
``datagram_received`` -- a bad packet costs the vehicle one callback, never the fleet's loop.

Addressing, as SITL does: the vehicle sends to every configured ``--out`` address and to every
peer it has received a valid frame from (bounded, oldest forgotten first), so a ground station
that connects to the vehicle's own port is answered there.

Signing (``vehicles.mavlink.signing``, the same check as the GCS's): once the vehicle has a key -- from
``--signing-key`` or provisioned by SETUP_SIGNING -- it signs everything it sends and refuses
every unsigned, badly signed or replayed frame before the autopilot sees it (an unsigned ARM is
counted in ``rejected_unsigned`` and does nothing); only verified frames teach it a peer.
SETUP_SIGNING is refused unless the operator marked the links trusted (``--trust-setup-signing``,
standing in for PX4's "USB only"), and a vehicle that already has a key takes a new one only in a
frame signed with the current key.
"""

from __future__ import annotations

import asyncio
import logging
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from vehicles.mavlink.hostport import Address
from vehicles.mavlink.lograte import LogLimiter
from vehicles.mavlink.signing import KEY_LEN, Signing, SigningError, Verdict, load_key, state_path_for

log = logging.getLogger("sim_vehicles.vehicle_udp")

MAX_PEERS = 16
RADIO: Address = ("radio", 0)  # where frames from the serial radio come from (not a UDP peer)


@dataclass
class Counters:
    """What a vehicle's link has seen; ``dropped_*`` never reached the autopilot."""

    rx_datagrams: int = 0
    rx_bytes: int = 0
    rx_messages: int = 0
    rx_mavlink1: int = 0
    dropped_garbage: int = 0  # bytes that are not a MAVLink frame start (runs counted once)
    dropped_bad_crc: int = 0
    dropped_truncated: int = 0  # a frame cut short by the end of its datagram
    dropped_malformed: int = 0  # bad header, length or flags
    dropped_unknown: int = 0  # a message id not in the dialect
    dropped_other_system: int = 0  # target_system / target_component is not this vehicle
    tx_messages: int = 0
    tx_errors: int = 0
    handler_errors: int = 0  # good messages whose handling raised (a bug: logged once per type)
    verified: int = 0  # signed with our key and fresh
    unsigned_allowed: int = 0  # unsigned but on the allow-list (never handed to the autopilot)
    unverified: int = 0  # no key: nothing checked
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    rejected_replay: int = 0
    rejected_setup_signing: int = 0  # SETUP_SIGNING over an untrusted link, or unsigned while keyed
    setup_signing_accepted: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    @property
    def dropped(self) -> int:
        return sum(v for k, v in asdict(self).items() if k.startswith(("dropped_", "rejected_")))


class _Sink:
    """File-like object for ``MAVLink(file=...)``: one packed frame in, one datagram per address out."""

    def __init__(self, link: VehicleLink) -> None:
        self._link = link

    def write(self, buf: bytes) -> None:
        self._link.send_bytes(bytes(buf))


def decode_datagram(parser: Any, data: bytes, counters: Counters, dialect: ModuleType) -> list[Any]:
    """All good messages of one datagram; every bad part is counted in ``counters``."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = dialect.HEADER_LEN_V1 + 2
    parser.have_prefix_error = False
    out: list[Any] = []
    try:
        msgs = parser.parse_buffer(data) or []
    except Exception:  # noqa: BLE001 - robust_parsing should prevent this; never let a peer crash us
        counters.dropped_malformed += 1
        return out
    for m in msgs:
        if isinstance(m, dialect.MAVLink_bad_data):
            reason = str(getattr(m, "reason", ""))
            if reason == "Bad prefix":
                counters.dropped_garbage += 1
            elif "CRC" in reason:
                counters.dropped_bad_crc += 1
            else:
                counters.dropped_malformed += 1
        elif isinstance(m, dialect.MAVLink_unknown):
            counters.dropped_unknown += 1
        else:
            out.append(m)
    if parser.buf_len() > 0:
        counters.dropped_truncated += 1
    parser.buf = bytearray()
    parser.buf_index = 0
    return out


class VehicleLink(asyncio.DatagramProtocol):
    """The socket of one vehicle; ``on_message(msg, addr)`` gets every good decoded message."""

    def __init__(
        self, dialect: ModuleType, sysid: int, outs: list[Address], on_message: Callable[[Any, Address], None]
    ) -> None:
        self.dialect = dialect
        self.counters = Counters()
        self.outs = list(dict.fromkeys(outs))
        self.peers: OrderedDict[Address, None] = OrderedDict()
        self.on_message = on_message
        self.transport: asyncio.DatagramTransport | None = None
        self.mav = dialect.MAVLink(_Sink(self), srcSystem=sysid, srcComponent=1)  # MAVLink 2 out
        self.parser = dialect.MAVLink(None)
        self.parser.robust_parsing = True
        self._failed_types: set[str] = set()
        self.signing = Signing(None)
        self.trust_setup_signing = False
        self.radio: Any = None  # a PtyRadio when the vehicle also has a serial telemetry radio
        self._limiter = LogLimiter()

    def configure_signing(self, signing: Signing, trust_setup_signing: bool = False) -> None:
        """Sign and check with ``signing`` from now on; ``trust_setup_signing``: accept SETUP_SIGNING."""
        self.signing = signing
        self.trust_setup_signing = trust_setup_signing
        signing.attach(self.mav)

    # -------------------------------------------------------------- asyncio callbacks
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Address) -> None:
        c = self.counters
        c.rx_datagrams += 1
        c.rx_bytes += len(data)
        self._handle(decode_datagram(self.parser, data, c, self.dialect), addr)

    # -------------------------------------------------------------- the radio (a serial line)
    def attach_radio(self, radio: Any) -> None:
        """Also speak over ``radio`` (:class:`sim_vehicles.radio.PtyRadio`): every frame out, a byte stream in."""
        self.radio = radio
        self._stream_parser = self.dialect.MAVLink(None)
        self._stream_parser.robust_parsing = True

    def stream_received(self, data: bytes) -> None:
        """Bytes from the radio: a stream, so a frame may span two reads (the parser keeps the rest)."""
        c = self.counters
        c.rx_bytes += len(data)
        try:
            msgs = self._stream_parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - robust_parsing should prevent this; never let a peer crash us
            c.dropped_malformed += 1
            return
        good = []
        for m in msgs:
            if isinstance(m, self.dialect.MAVLink_bad_data):
                c.dropped_bad_crc += 1 if "CRC" in str(getattr(m, "reason", "")) else 0
                c.dropped_garbage += 0 if "CRC" in str(getattr(m, "reason", "")) else 1
            elif isinstance(m, self.dialect.MAVLink_unknown):
                c.dropped_unknown += 1
            else:
                good.append(m)
        self._handle(good, RADIO)

    def _handle(self, msgs: list[Any], addr: Address) -> None:
        c = self.counters
        for m in msgs:
            verdict = self.signing.check(bytes(m.get_msgbuf()))
            setattr(c, verdict.value, getattr(c, verdict.value) + 1)
            if m.get_type() == "SETUP_SIGNING":
                self._setup_signing(m, verdict, addr)
                continue
            if verdict is not Verdict.VERIFIED and verdict is not Verdict.UNVERIFIED:
                continue  # rejected, or unsigned-but-allowed: counted, never reaches the autopilot
            self._learn(addr)
            c.rx_messages += 1
            if bytes(m.get_msgbuf()[:1]) == b"\xfe":
                c.rx_mavlink1 += 1
            try:
                self.on_message(m, addr)
            except Exception:  # a handler bug must not take the fleet down; say it once per type
                self.counters.handler_errors += 1
                if m.get_type() not in self._failed_types:
                    self._failed_types.add(m.get_type())
                    log.exception("sysid %d: handler failed on %s", self.mav.srcSystem, m.get_type())

    def _learn(self, addr: Address) -> None:
        if addr != RADIO and addr not in self.peers and addr not in self.outs:
            self.peers[addr] = None
            while len(self.peers) > MAX_PEERS:
                self.peers.popitem(last=False)

    def _setup_signing(self, m: Any, verdict: Verdict, addr: Address) -> None:
        """SETUP_SIGNING for this vehicle: take the key only over a trusted link (the key is never logged)."""
        c = self.counters
        sysid = self.mav.srcSystem
        why = None
        if m.target_system != sysid:
            why = f"for sysid {m.target_system}"
        elif not self.trust_setup_signing:
            why = "links not trusted for provisioning (--trust-setup-signing)"
        elif self.signing.enabled and verdict is not Verdict.VERIFIED:
            why = f"already keyed and the frame is {verdict.value}"
        if why is not None:
            c.rejected_setup_signing += 1
            if self._limiter.allow(("setup_signing", addr)):
                log.warning("sysid %d: SETUP_SIGNING from %s:%d refused: %s", sysid, *addr, why)
            return
        key = bytes(m.secret_key)
        self.signing.rekey(key if len(key) == KEY_LEN else None, m.initial_timestamp)
        self.signing.attach(self.mav)
        c.setup_signing_accepted += 1
        self._learn(addr)  # the provisioner hears our first signed frames: its proof that the key took
        log.warning(
            "sysid %d: signing %s by SETUP_SIGNING from %s:%d",
            sysid,
            "provisioned" if self.signing.enabled else "turned off",
            *addr,
        )

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable for an --out nobody listens on: normal until the GCS starts
        self.counters.tx_errors += 1

    # -------------------------------------------------------------- sending
    @property
    def addresses(self) -> list[Address]:
        return self.outs + [a for a in self.peers if a not in self.outs]

    def send(self, msg: Any) -> None:
        """Pack ``msg`` as MAVLink 2 from (sysid, compid 1), signed when keyed, and send it to every address."""
        self.signing.prepare(self.mav)
        self.mav.send(msg)

    def send_bytes(self, buf: bytes) -> None:
        if self.radio is not None:
            self.radio.send(buf)
        if self.transport is None or self.transport.is_closing():
            return
        self.counters.tx_messages += 1
        for addr in self.addresses:
            try:
                self.transport.sendto(buf, addr)
            except OSError:
                self.counters.tx_errors += 1

    @property
    def port(self) -> int:
        assert self.transport is not None
        return int(self.transport.get_extra_info("sockname")[1])


def configure_signing(vehicles: list[Any], key_path: Path | None, trust_setup_signing: bool) -> None:
    """Give every vehicle its own signing state (one replay/timestamp file per sysid beside the key).

    A key that cannot be used is a config error (exit 2), raised before any socket is opened.
    """
    from vehicles.core.config import ConfigError

    if key_path is None and not trust_setup_signing:
        return
    try:
        key = load_key(key_path) if key_path is not None else None
        for v in vehicles:
            state = state_path_for(key_path, v.sysid) if key_path is not None else None
            v.link.configure_signing(Signing(key, state_path=state), trust_setup_signing)
    except SigningError as exc:
        raise ConfigError(str(exc)) from None
