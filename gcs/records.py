"""What a mission leaves behind: a MAVLink telemetry log and a JSON-lines mission log.

* ``mission.tlog`` -- the format MAVProxy and QGroundControl write: every frame sent or received,
  each preceded by its wall-clock time as a big-endian uint64 of microseconds since the epoch.
  pymavlink's ``mavutil.mavlink_connection(path)`` and ``mavlogdump.py`` read it as it is.
* ``mission.jsonl`` -- one JSON object per line: a record per planning step (assignments,
  commanded positions, tracks, believed metrics) plus the mission's events (phases, vehicles lost
  and found, the end).  ``gcs evaluate --mission`` reads the step times from it.

Both are flushed at least every second (:data:`FLUSH_S`), so a crash loses at most the last second.
"""

from __future__ import annotations

import json
import struct
import time
from pathlib import Path
from typing import Any, BinaryIO, TextIO

import numpy as np

FLUSH_S = 0.5


class TlogWriter:
    """Appends timestamped raw frames; implements the link's ``Recorder`` protocol."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: BinaryIO | None = open(path, "wb")  # noqa: SIM115 - open for the whole mission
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
    """JSON lines, one record per call, flushed within :data:`FLUSH_S`."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: TextIO | None = open(path, "w", encoding="utf-8")  # noqa: SIM115 - open for the whole mission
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
