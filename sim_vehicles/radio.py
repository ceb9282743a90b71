"""A telemetry radio on a pseudo-terminal: the serial path a SiK-style radio gives a ground station.

Real fleets talk over serial radios (SiK, RFD900) at 57600 baud as often as over networks.  The
emulator opens one pseudo-terminal per vehicle: the ground station opens its slave side
(``gcs serve --serial /dev/pts/N:57600``) exactly as it would open ``/dev/ttyUSB0``, and the emulator
shapes the master side like the radio would:

* **bandwidth** -- ``baud / 10`` bytes per second each way (8N1: ten bits per byte), by a token
  bucket; a pseudo-terminal has no baud rate of its own, so without this a test would never see
  the limit (the fleet passes ``baud x speedup``: the air rate counts simulated seconds);
* **a bounded buffer** -- frames that would wait more than ``buffer_bytes`` are dropped whole and
  counted, as a radio's FIFO overflows (the sender learns nothing: it is a radio);
* **fades** -- scheduled outages (``--serial-outage START:DURATION``, wall seconds after start) drop
  everything in both directions, as a vehicle flying behind a hill.

Bytes read from the ground station go to ``on_bytes`` (a stream: frames may span reads).  Counters
in :class:`RadioStats` end up in the fleet's ``--stats`` file, so the bandwidth a mission uses can
be measured per vehicle.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import pty
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass

from sim_vehicles.netem.impairment import Outage  # one fade schedule for the proxy and the radio


@dataclass
class RadioStats:
    tx_bytes: int = 0
    rx_bytes: int = 0
    tx_frames: int = 0
    dropped_overflow: int = 0  # frames that did not fit in the radio's buffer
    dropped_outage: int = 0  # frames sent during a fade
    dropped_no_reader: int = 0  # frames the pseudo-terminal could not take (no GCS has opened it yet)
    rx_dropped_outage: int = 0  # bytes from the GCS lost in a fade

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class PtyRadio:
    """One vehicle's radio; see the module docstring.  :meth:`open` before use, :meth:`close` after."""

    def __init__(
        self,
        baud: float,
        on_bytes: Callable[[bytes], None],
        buffer_bytes: int = 4096,
        outages: tuple[Outage, ...] = (),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.rate = baud / 10.0  # bytes per second
        self.on_bytes = on_bytes
        self.buffer_bytes = buffer_bytes
        self.outages = outages
        self.clock = clock
        self.stats = RadioStats()
        self.path = ""
        self._master = self._slave = -1
        self._queue: deque[bytes] = deque()
        self._queued = 0
        self._tx_tokens = self._rx_tokens = 0.0
        self._tx_at = self._rx_at = 0.0
        self._t0 = 0.0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pump: asyncio.TimerHandle | None = None
        self._reading = False

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> str:
        """Create the pseudo-terminal; returns the path the ground station opens."""
        self._loop = asyncio.get_running_loop()
        self._master, self._slave = pty.openpty()
        tty.setraw(self._master)
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        # Our own slave descriptor stays open, so the master never sees EIO while no GCS has it open.
        self.path = os.ttyname(self._slave)
        self._t0 = self._tx_at = self._rx_at = self.clock()
        self._resume_reading()
        return self.path

    def close(self) -> None:
        if self._pump is not None:
            self._pump.cancel()
        if self._loop is not None and self._master >= 0:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(self._master)
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1

    def fade(self, duration_s: float) -> None:
        """A fade from now on for ``duration_s`` wall seconds (``kill -USR1`` of the fleet: a test's
        "mid-mission")."""
        self.outages = (
            *self.outages,
            Outage(start_s=max(0.0, self.clock() - self._t0), duration_s=duration_s),
        )

    def in_outage(self) -> bool:
        t = self.clock() - self._t0
        return any(o.covers(t) for o in self.outages)

    # ------------------------------------------------------------------ to the GCS
    def send(self, frame: bytes) -> None:
        """Queue one frame for the air; dropped whole if the buffer is full or the radio fades."""
        if self._master < 0:
            return
        if self.in_outage():
            self.stats.dropped_outage += 1
            return
        if self._queued + len(frame) > self.buffer_bytes:
            self.stats.dropped_overflow += 1
            return
        self._queue.append(frame)
        self._queued += len(frame)
        self.stats.tx_frames += 1
        self._drain()

    def _drain(self) -> None:
        now = self.clock()
        # Air time that passed while frames waited was spent sending them (even if our loop was late to
        # notice); air time with nothing queued is gone.
        self._tx_tokens = min(
            self._queued + self.rate * 0.05, self._tx_tokens + (now - self._tx_at) * self.rate
        )
        self._tx_at = now
        while self._queue and self._tx_tokens >= len(self._queue[0]):
            frame = self._queue.popleft()
            self._queued -= len(frame)
            self._tx_tokens -= len(frame)
            try:
                os.write(self._master, frame)
                self.stats.tx_bytes += len(frame)
            except (BlockingIOError, OSError):  # nobody reads the slave yet: the frame is lost, as on the air
                self.stats.dropped_no_reader += 1
        if self._queue and self._pump is None and self._loop is not None:
            wait = (len(self._queue[0]) - self._tx_tokens) / self.rate
            self._pump = self._loop.call_later(max(0.001, wait), self._pumped)

    def _pumped(self) -> None:
        self._pump = None
        self._drain()

    # ------------------------------------------------------------------ from the GCS
    def _resume_reading(self) -> None:
        if self._loop is not None and self._master >= 0 and not self._reading:
            self._loop.add_reader(self._master, self._readable)
            self._reading = True

    def _readable(self) -> None:
        now = self.clock()
        self._rx_tokens = min(self.rate * 0.05 + 64.0, self._rx_tokens + (now - self._rx_at) * self.rate)
        self._rx_at = now
        if self._rx_tokens < 1.0:  # the air is busy: leave the bytes in the kernel's buffer a while
            assert self._loop is not None
            self._loop.remove_reader(self._master)
            self._reading = False
            self._loop.call_later(max(0.001, (1.0 - self._rx_tokens) / self.rate), self._resume_reading)
            return
        try:
            data = os.read(self._master, int(self._rx_tokens))
        except (BlockingIOError, OSError):
            return
        self._rx_tokens -= len(data)
        if self.in_outage():
            self.stats.rx_dropped_outage += len(data)
            return
        self.stats.rx_bytes += len(data)
        self.on_bytes(data)
