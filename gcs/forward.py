"""Other ground tools alongside: mirror the vehicles' traffic to monitors, carry back only what cannot command.

Why: in the field a GCS rarely flies alone -- QGroundControl or MAVProxy watch the same vehicles,
usually through mavlink-router.  ``gcs serve --forward udp:HOST:PORT`` (repeatable) does that
routing itself: every frame the link accepts from a vehicle is copied, unchanged, to every monitor;
what a monitor sends is parsed and passed on to the vehicle it targets *only if it is a request to
read*, because the GCS must stay the only one commanding (two commanders fight over modes and
setpoints; a monitor's HEARTBEAT would keep PX4's data-link failsafe from noticing that the GCS
died).  A monitor MAY: read parameters, download missions, request messages and capabilities,
ask for home, time-sync.  It MAY NOT (dropped, counted, logged once per kind): send HEARTBEATs to
the vehicles, any other COMMAND_LONG/COMMAND_INT (arm, take-off, modes, land ...), SET_MODE,
setpoints, PARAM_SET, mission uploads, RC/manual control, or change stream rates.

Each monitor has its own UDP socket (bound to 127.0.0.1 for a loopback monitor, else to all
interfaces); the link's sysid-hijack protection is unaffected, since monitors never enter it.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass, field
from typing import Any

from vehicles.mavlink.hostport import Address, parse_host_port
from vehicles.mavlink.transports import UdpEndpoint

log = logging.getLogger("gcs.forward")


READ_ONLY_MESSAGES = frozenset(
    {
        "PARAM_REQUEST_LIST",
        "PARAM_REQUEST_READ",
        "PARAM_EXT_REQUEST_LIST",
        "PARAM_EXT_REQUEST_READ",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_ACK",
        "TIMESYNC",
    }
)
# MAV_CMD_GET_HOME_POSITION, MAV_CMD_GET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE,
# MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, MAV_CMD_REQUEST_PROTOCOL_VERSION
READ_ONLY_COMMANDS = frozenset({410, 510, 512, 519, 520})


def parse_forward(value: str) -> Address:
    """``udp:HOST:PORT`` -> (host, port), with a one-line reason when it is not one."""
    scheme, _, rest = value.partition(":")
    if scheme != "udp":
        raise ValueError(f"--forward = {value!r}: expected udp:HOST:PORT")
    return parse_host_port("--forward", rest)


def may_pass(msg: Any) -> bool:
    """Whether a monitor's message may reach a vehicle (a request to read, see the module docstring)."""
    mtype = msg.get_type()
    if mtype in ("COMMAND_LONG", "COMMAND_INT"):
        return int(msg.command) in READ_ONLY_COMMANDS
    return mtype in READ_ONLY_MESSAGES


@dataclass
class ForwardStats:
    to_monitors: int = 0
    from_monitors: int = 0
    passed: int = 0
    refused: dict[str, int] = field(default_factory=dict)
    bad: int = 0


class _Monitor(UdpEndpoint):
    """A monitor's own socket: what the monitor sends goes through the forwarder's gate (:func:`may_pass`)."""

    def __init__(self, fwd: Forwarder, address: Address) -> None:
        super().__init__(lambda data, _src: fwd.from_monitor(data, address))
        self.address = address

    def error_received(self, exc: Exception) -> None:
        log.debug("forward %s:%d: %s", *self.address, exc)  # a monitor not (yet) listening


class Forwarder:
    """Mirrors a :class:`vehicles.mavlink.link.MavLink`'s vehicles to monitors; register :meth:`feed` as a handler."""

    def __init__(self, link: Any, monitors: list[Address]) -> None:
        self.link = link
        self.addresses = monitors
        self.stats = ForwardStats()
        self._monitors: list[_Monitor] = []
        self._parsers: dict[Address, Any] = {}

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        for addr in self.addresses:
            local = "127.0.0.1" if addr[0].startswith("127.") or addr[0] == "localhost" else "0.0.0.0"
            _, proto = await loop.create_datagram_endpoint(
                lambda a=addr: _Monitor(self, a), local_addr=(local, 0)
            )
            self._monitors.append(proto)
            p = self.link.dialect.MAVLink(None)
            p.robust_parsing = True
            self._parsers[addr] = p
            log.info("forwarding vehicle traffic to %s:%d", *addr)
        self.link.add_handler(self.feed)

    def feed(self, msg: Any) -> None:
        """A frame the link accepted from a vehicle: to every monitor, unchanged."""
        frame = bytes(msg.get_msgbuf())
        for m in self._monitors:
            if m.transport is not None:
                m.write(frame, m.address)
                self.stats.to_monitors += 1

    def from_monitor(self, data: bytes, addr: Address) -> None:
        parser = self._parsers[addr]
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a monitor's garbage must not reach the loop
            msgs = []
            self.stats.bad += 1
        for msg in msgs:
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                self.stats.bad += 1
                continue
            self.stats.from_monitors += 1
            if not may_pass(msg):
                kind = mtype if not mtype.startswith("COMMAND_") else f"{mtype}:{int(msg.command)}"
                if kind not in self.stats.refused:
                    log.warning(
                        "monitor %s:%d sent %s: not passed on (the GCS is the only one commanding)",
                        *addr,
                        kind,
                    )
                self.stats.refused[kind] = self.stats.refused.get(kind, 0) + 1
                continue
            target = int(getattr(msg, "target_system", 0) or 0)
            if self.link.send_raw(target, bytes(msg.get_msgbuf())):
                self.stats.passed += 1

    def close(self) -> None:
        self.link.remove_handler(self.feed)
        for m in self._monitors:
            m.close()
        self._monitors.clear()

    def report(self) -> dict:
        s = self.stats
        return {
            "to_monitors": s.to_monitors,
            "from_monitors": s.from_monitors,
            "passed": s.passed,
            "refused": dict(s.refused),
            "bad": s.bad,
        }
