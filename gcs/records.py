"""What a mission leaves behind: a MAVLink telemetry log and a JSON-lines mission log.

* ``mission.tlog`` -- the format MAVProxy and QGroundControl write: every frame sent or received,
  each preceded by its wall-clock time as a big-endian uint64 of microseconds since the epoch.
  pymavlink's ``mavutil.mavlink_connection(path)`` and ``mavlogdump.py`` read it as it is.
* ``mission.jsonl`` -- one JSON object per line: a record per planning step (assignments,
  commanded positions, tracks, believed metrics) plus the mission's events (phases, vehicles lost
  and found, the end).  ``gcs evaluate --mission`` reads the step times from it.

Both are flushed at least every second (:data:`FLUSH_S` here, and ``gcs serve``'s flusher task), so a
crash -- even ``kill -9``, which runs no handler -- loses at most the last second: what was flushed is
in the kernel's page cache and reaches the disk without the process.  Each flush writes a prefix of
the stream, so a killed GCS leaves at most one torn record at the end: a partial last line, a
partial last (timestamp, frame).  Every reader tolerates it (:func:`read_jsonl`, pymavlink's tlog
reader), and a writer opened with ``append=True`` (a restarted mission) first cuts it off
(:func:`repair`), so the records it appends start on a clean boundary.
"""

from __future__ import annotations

import json
import struct
import time
from pathlib import Path
from typing import Any, BinaryIO, TextIO

import numpy as np

FLUSH_S = 0.5


MAVLINK1_STX, MAVLINK2_STX = 0xFE, 0xFD
MAVLINK2_SIGNED = 0x01  # incompat_flags bit: a 13-byte signature follows the CRC
STAMP = 8  # the big-endian uint64 in front of each frame


def tlog_complete_prefix(data: bytes) -> int:
    """Length of the leading run of whole (timestamp, frame) records of a tlog.

    Walks the records by their MAVLink length fields (v1: 8 + payload bytes; v2: 12 + payload,
    13 more when signed); stops at the first record cut short or not starting with a frame.
    """
    pos, n = 0, len(data)
    while pos + STAMP + 3 <= n:
        stx = data[pos + STAMP]
        length = data[pos + STAMP + 1]
        if stx == MAVLINK2_STX:
            size = 12 + length + (13 if data[pos + STAMP + 2] & MAVLINK2_SIGNED else 0)
        elif stx == MAVLINK1_STX:
            size = 8 + length
        else:
            break
        if pos + STAMP + size > n:
            break
        pos += STAMP + size
    return pos


def jsonl_complete_prefix(data: bytes) -> int:
    """Length up to and including the last newline: a torn last line is not part of it."""
    return data.rfind(b"\n") + 1


def repair(path: Path, complete_prefix) -> int:
    """Cut a torn last record off ``path`` (in place); returns the bytes removed (0: already whole)."""
    if not path.exists():
        return 0
    data = path.read_bytes()
    keep = complete_prefix(data)
    if keep < len(data):
        with open(path, "r+b") as fh:
            fh.truncate(keep)
    return len(data) - keep


class TlogWriter:
    """Appends timestamped raw frames; implements the link's ``Recorder`` protocol.

    ``append=True`` continues an existing tlog (a restarted mission) after cutting off a torn last
    record, so pymavlink reads straight through the restart."""

    def __init__(self, path: Path, append: bool = False) -> None:
        self.path = path
        self.repaired = repair(path, tlog_complete_prefix) if append else 0
        self._fh: BinaryIO | None = open(path, "ab" if append else "wb")  # noqa: SIM115 - open for the whole mission
        self._last_flush = time.monotonic()
        self.frames = 0

    def write(self, frame: bytes) -> None:
        if self._fh is None:
            return
        self._fh.write(struct.pack(">Q", int(time.time() * 1e6)) + frame)
        self.frames += 1
        now = time.monotonic()
        if now - self._last_flush >= FLUSH_S:
            self._fh.flush()
            self._last_flush = now

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


class MissionLog:
    """JSON lines, one record per call, flushed within :data:`FLUSH_S` (events at once).

    ``append=True`` continues an existing log after cutting off a torn last line."""

    def __init__(self, path: Path, append: bool = False) -> None:
        self.path = path
        self.repaired = repair(path, jsonl_complete_prefix) if append else 0
        self._fh: TextIO | None = open(path, "a" if append else "w", encoding="utf-8")  # noqa: SIM115
        self._last_flush = time.monotonic()

    def record(self, kind: str, **fields: Any) -> None:
        if self._fh is None:
            return
        rec = {"kind": kind, "wall": time.time(), **_plain(fields)}
        self._fh.write(json.dumps(rec, allow_nan=False, default=str) + "\n")
        now = time.monotonic()
        if now - self._last_flush >= FLUSH_S or kind != "step":
            self._fh.flush()
            self._last_flush = now

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def read_jsonl(path: Path) -> list[dict]:
    """All records of a JSON-lines file; a torn last line (a crash mid-write) is skipped."""
    out = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out
