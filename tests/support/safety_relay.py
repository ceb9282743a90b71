"""A UDP relay between ``sim_vehicles spawn`` and ``gcs serve`` that can misbehave on purpose.

Real datagrams on 127.0.0.1 both ways (it is a man in the middle, not a mock): the fleet sends to
the relay's port; for every vehicle socket it hears, the relay opens an upstream socket of its own
towards the GCS, so the GCS sees one address per vehicle, and it forwards the GCS's replies back.
The test can then, per sysid: drop the GCS's setpoints (the vehicle's offboard-loss failsafe
fires), replace them with its own (push a vehicle above the ceiling), or send frames *from that
vehicle's own address* (a NaN detection).  Frames are parsed with pymavlink only to learn sysids
and message ids; what is forwarded is the original bytes.
"""

from __future__ import annotations

import selectors
import socket
import threading
from typing import Any

from pymavlink.dialects.v20 import common as dialect
from waiting import wait_until

SETPOINT_IDS = {84, 86}  # SET_POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_GLOBAL_INT


def _sysid_msgid(data: bytes) -> tuple[int | None, int | None]:
    if len(data) >= 10 and data[0] == 0xFD:
        return data[5], data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[3], data[5]
    return None, None


class Relay:
    def __init__(self) -> None:
        self.down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the fleet talks to this one
        self.down.bind(("127.0.0.1", 0))
        self.gcs: tuple[str, int] | None = None
        self.up: dict[tuple[str, int], socket.socket] = {}  # vehicle address -> our socket towards the GCS
        self.addr_of: dict[int, tuple[str, int]] = {}  # sysid -> vehicle address
        self.drop_setpoints: set[int] = set()
        self._last_position: dict[int, bytes] = {}  # sysid -> the last GLOBAL_POSITION_INT frame, undecoded
        self.dropped = 0
        self._parser = dialect.MAVLink(None)
        self._parser.robust_parsing = True
        self._sel = selectors.DefaultSelector()
        self._sel.register(self.down, selectors.EVENT_READ, None)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def position(self) -> dict[int, Any]:
        """Sysid -> the last GLOBAL_POSITION_INT heard from it, decoded now: decoding every one as it passed
        cost the test process more CPU than relaying them."""
        with self._lock:
            frames = dict(self._last_position)
        out = {}
        for sysid, data in frames.items():
            for m in self._parser.parse_buffer(data) or []:
                if m.get_type() == "GLOBAL_POSITION_INT":
                    out[sysid] = m
        return out

    @property
    def port(self) -> int:
        return self.down.getsockname()[1]

    def start(self, gcs_port: int) -> Relay:
        self.gcs = ("127.0.0.1", gcs_port)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        for s in [self.down, *self.up.values()]:
            s.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._sel.select(0.05):
                sock: socket.socket = key.fileobj  # type: ignore[assignment]
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.down:
                    self._from_vehicle(data, addr)
                else:
                    self._from_gcs(data, key.data)

    def _from_vehicle(self, data: bytes, addr: tuple[str, int]) -> None:
        with self._lock:
            up = self.up.get(addr)
            if up is None:
                up = self.up[addr] = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                up.bind(("127.0.0.1", 0))
                self._sel.register(up, selectors.EVENT_READ, addr)
            sysid, msgid = _sysid_msgid(data)
            if sysid is not None:
                self.addr_of.setdefault(sysid, addr)
            # GLOBAL_POSITION_INT: where each vehicle is, kept undecoded until a test asks
            if msgid == 33 and sysid is not None:
                self._last_position[sysid] = data
        up.sendto(data, self.gcs)

    def _from_gcs(self, data: bytes, vehicle: tuple[str, int]) -> None:
        _, msgid = _sysid_msgid(data)
        if msgid in SETPOINT_IDS:
            with self._lock:
                target = next((s for s, a in self.addr_of.items() if a == vehicle), None)
                if target in self.drop_setpoints:
                    self.dropped += 1
                    return
        self.down.sendto(data, vehicle)

    # ------------------------------------------------------------------ what tests do
    def wait_for(self, sysid: int, timeout: float = 30.0) -> None:
        wait_until(
            lambda: sysid in self.addr_of and sysid in self.position,
            f"the relay to hear a position from sysid {sysid}",
            timeout,
            poll=0.05,
        )

    def to_vehicle(self, sysid: int, msg: Any, src: int = 255, compid: int = 190) -> None:
        """Send ``msg`` to vehicle ``sysid`` as a ground station would (from the relay's port)."""
        mav = dialect.MAVLink(None, srcSystem=src, srcComponent=compid)
        self.down.sendto(bytes(msg.pack(mav)), self.addr_of[sysid])

    def as_vehicle(self, sysid: int, msg: Any, compid: int = 1) -> None:
        """Send ``msg`` to the GCS from vehicle ``sysid``'s own address, in its name."""
        mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        with self._lock:
            up = self.up[self.addr_of[sysid]]
        up.sendto(bytes(msg.pack(mav)), self.gcs)
