"""Test support: start a real ``sim_vehicles spawn`` process and talk to it with pymavlink's codec.

Why here and not in tests/: the GCS's tests need the same fleet-in-a-subprocess to fly against,
and importing this from a test does not make the GCS depend on the emulator at run time.
Nothing here is mocked: the fleet is the real console script, the client a real UDP socket on
127.0.0.1 with the project dialect's codec, and every wait is bounded by a timeout.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from vehicles.mavlink.dialect import load
from vehicles.mavlink.link import RECEIVE_BUFFER

ANNOUNCE = re.compile(r"sysid (\d+) on udp 127\.0\.0\.1:(\d+)")
GCS_SYSID, GCS_COMPID = 255, 190


class FleetProcess:
    """A running ``sim_vehicles spawn``; ``ports`` maps sysid -> the vehicle's UDP port."""

    def __init__(self, proc: subprocess.Popen[str], ports: dict[int, int], stats: Path | None) -> None:
        self.proc = proc
        self.ports = ports
        self.stats_path = stats
        self.stderr = ""

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then wait; returns the exit status (kills only if it does not stop in time)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            _, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        self.stderr = err or ""
        return self.proc.returncode

    def stats(self) -> dict[str, Any]:
        import json

        assert self.stats_path is not None, "start the fleet with stats=True"
        return json.loads(self.stats_path.read_text())


def fleet_command() -> list[str]:
    """The installed ``sim_vehicles`` console script of this interpreter's environment."""
    script = Path(sys.executable).with_name("sim_vehicles")
    return [str(script)] if script.exists() else [sys.executable, "-m", "sim_vehicles.cli"]


@contextlib.contextmanager
def spawn_fleet(
    *args: str, tmp: Path, count: int = 1, stats: bool = True, ready_timeout: float = 30.0
) -> Iterator[FleetProcess]:
    """Run ``sim_vehicles spawn --count N *args`` until the block ends; yield once all are listening."""
    stats_path = tmp / "fleet-stats.json" if stats else None
    cmd = [*fleet_command(), "spawn", "--count", str(count), *args]
    if stats_path is not None:
        cmd += ["--stats", str(stats_path)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    fleet = FleetProcess(proc, {}, stats_path)
    try:
        deadline = time.monotonic() + ready_timeout
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                fleet.stop()
                raise RuntimeError(f"sim_vehicles exited early ({proc.returncode}): {fleet.stderr.strip()}")
            m = ANNOUNCE.search(line)
            if m:
                fleet.ports[int(m.group(1))] = int(m.group(2))
            if "ready:" in line:
                break
        else:
            raise RuntimeError("sim_vehicles did not get ready in time")
        yield fleet
    finally:
        fleet.stop()


class MavClient:
    """A minimal ground station: one UDP socket on 127.0.0.1, the dialect's MAVLink 2 codec.

    It learns each vehicle's address from the datagrams it receives (the fleet sends to our port,
    given to it as ``--out``), keeps every decoded message in ``inbox`` for the waits, and
    counts what it saw per (sysid, type).
    """

    def __init__(self, sysid: int = GCS_SYSID, compid: int = GCS_COMPID, mavlink1: bool = False) -> None:
        self.d = load()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(
            socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER
        )  # a stalled test loses nothing
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = self.d.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = self.d.MAVLink(None)
        self.parser.robust_parsing = True
        self.mavlink1 = mavlink1
        self.addr: dict[int, tuple[str, int]] = {}
        self.inbox: list[tuple[int, Any]] = []
        self.received = 0
        self.seen: dict[tuple[int, str], int] = {}
        self.raw_first_byte: dict[int, int] = {}

    @property
    def out(self) -> str:
        return f"127.0.0.1:{self.port}"

    def close(self) -> None:
        self.sock.close()

    # ------------------------------------------------------------------ receiving
    def pump(self, duration: float) -> None:
        """Receive everything queued, then for ``duration`` seconds more.

        Everything queued first: a client that read one datagram per call fell behind a fleet's
        telemetry, and once the socket's buffer was full the kernel dropped what came next -- a
        COMMAND_ACK among them (a test waited 30 s for an answer that had been sent).
        """
        end = time.monotonic() + duration
        while True:
            self._drain()
            remaining = end - time.monotonic()
            if remaining <= 0:
                return
            self.sock.settimeout(min(0.05, remaining))
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self._absorb(data, addr)

    def _drain(self, limit: int = 100_000) -> None:
        """Absorb the datagrams already queued on the socket, without waiting."""
        self.sock.settimeout(0.0)
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            self._absorb(data, addr)

    def _absorb(self, data: bytes, addr: tuple[str, int]) -> None:
        self.parser.buf, self.parser.buf_index = bytearray(), 0
        for m in self.parser.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA" or m.get_type().startswith("UNKNOWN"):
                continue
            sysid = m.get_srcSystem()
            self.addr[sysid] = addr
            self.raw_first_byte[sysid] = data[0]
            key = (sysid, m.get_type())
            self.seen[key] = self.seen.get(key, 0) + 1
            self.received += 1
            self.inbox.append((self.received, m))
        if len(self.inbox) > 40000:
            del self.inbox[:20000]

    def mark(self) -> int:
        """A point in the stream: ``wait(after=mark)`` only sees messages received after it."""
        self.pump(0.0)
        return self.received

    def wait(
        self,
        mtype: str,
        sysid: int | None = None,
        pred: Callable[[Any], bool] | None = None,
        timeout: float = 30.0,
        after: int | None = None,
    ) -> Any:
        """The first message of ``mtype`` from ``sysid`` received after ``after`` satisfying ``pred``."""
        end = time.monotonic() + timeout
        start = 0 if after is None else after
        checked = 0  # inbox entries with number <= checked did not match
        while True:
            for n, m in self.inbox:
                if n <= max(start, checked):
                    continue
                checked = n
                if (
                    m.get_type() == mtype
                    and (sysid is None or m.get_srcSystem() == sysid)
                    and (pred is None or pred(m))
                ):
                    return m
            if time.monotonic() > end:
                what = "" if pred is None else " matching the condition"
                raise TimeoutError(f"no {mtype}{what} from sysid {sysid} within {timeout} s")
            self.pump(0.02)

    def latest(self, mtype: str, sysid: int, timeout: float = 30.0) -> Any:
        """A fresh ``mtype`` from ``sysid`` (received after this call)."""
        return self.wait(mtype, sysid, timeout=timeout, after=self.mark())

    def last(self, mtype: str, sysid: int) -> Any:
        """The most recent ``mtype`` from ``sysid`` received so far (no waiting), or None."""
        for _, m in reversed(self.inbox):
            if m.get_type() == mtype and m.get_srcSystem() == sysid:
                return m
        return None

    def statustexts(self, sysid: int, after: int = 0) -> list[str]:
        return [
            m.text
            for n, m in self.inbox
            if n > after and m.get_type() == "STATUSTEXT" and m.get_srcSystem() == sysid
        ]

    # ------------------------------------------------------------------ sending
    def send(self, sysid: int, msg: Any) -> None:
        buf = msg.pack(self.mav, force_mavlink1=self.mavlink1)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.sendto(buf, self.addr[sysid])

    def send_raw(self, sysid: int, data: bytes) -> None:
        self.sock.sendto(data, self.addr[sysid])

    def heartbeat(self, sysid: int) -> None:
        self.send(sysid, self.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID

    def command(
        self, sysid: int, command: int, *params: float, target: int | None = None, timeout: float = 30.0
    ) -> int:
        """COMMAND_LONG to ``sysid`` (or ``target``'s id, to test routing); returns the ACK's result."""
        p = list(params) + [0.0] * (7 - len(params))
        tgt = sysid if target is None else target
        mark = self.mark()
        self.send(sysid, self.mav.command_long_encode(tgt, 1, command, 0, *p))
        ack = self.wait(
            "COMMAND_ACK", sysid, pred=lambda m: m.command == command, timeout=timeout, after=mark
        )
        return int(ack.result)

    def wait_heartbeats(self, sysids: set[int], timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while not sysids <= set(self.addr):
            if time.monotonic() > end:
                raise TimeoutError(f"heartbeats from {sorted(sysids - set(self.addr))} missing")
            self.pump(0.05)


IGNORE_VEL_ACC_YAW = 8 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048  # POSITION_TARGET_TYPEMASK: position only


def local_setpoint(client: MavClient, sysid: int, north: float, east: float, down: float) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) of a position only."""
    return client.mav.set_position_target_local_ned_encode(
        0, sysid, 1, 1, IGNORE_VEL_ACC_YAW, north, east, down, 0, 0, 0, 0, 0, 0, 0, 0
    )


def stream_until(
    client: MavClient,
    sysid: int,
    make: Callable[[], Any] | None,
    until: Callable[[], Any],
    timeout: float = 60.0,
    period: float = 0.05,
    also: Callable[[], None] | None = None,
) -> Any:
    """Send ``make()`` (if given) and call ``also()`` every ``period`` wall s until ``until()`` is truthy."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if make is not None:
            client.send(sysid, make())
        if also is not None:
            also()
        client.pump(period)
        result = until()
        if result:
            return result
    raise TimeoutError(f"condition not reached within {timeout} s of streaming to sysid {sysid}")


def take_off(client: MavClient, sysid: int, altitude: float, timeout: float = 60.0) -> None:
    """Arm, MAV_CMD_NAV_TAKEOFF to ``altitude`` m above home, wait until there and in HOLD."""
    home = client.latest("HOME_POSITION", sysid)
    assert client.command(sysid, 400, 1) == 0, "arm refused"
    amsl = home.altitude / 1000.0 + altitude
    assert client.command(sysid, 22, 0, 0, 0, float("nan"), float("nan"), float("nan"), amsl) == 0
    client.wait(
        "GLOBAL_POSITION_INT", sysid, pred=lambda m: m.relative_alt > (altitude - 0.5) * 1000, timeout=timeout
    )
    client.wait("HEARTBEAT", sysid, pred=lambda m: m.custom_mode == HOLD_MODE, timeout=timeout)


HOLD_MODE = (3 << 24) | (4 << 16)  # PX4 AUTO.LOITER
RTL_MODE = (5 << 24) | (4 << 16)  # PX4 AUTO.RTL
LAND_MODE = (6 << 24) | (4 << 16)  # PX4 AUTO.LAND
OFFBOARD_MODE = 6 << 16


def write_config(tmp: Path, text: str, name: str = "fleet.toml") -> Path:
    """A test config: the text is TOML; unset sections keep the paper's defaults."""
    path = tmp / name
    path.write_text(text)
    return path
