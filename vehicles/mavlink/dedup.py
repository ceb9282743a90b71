"""One vehicle heard on several links is one vehicle: the same frame arriving twice is dropped.

A vehicle with two radios (or a radio and a network bridge) sends each frame on both; the GCS
takes the first copy and drops the second.  Two copies are the same frame when they agree on
(sysid, compid, sequence number, message id, CRC and, if signed, signature): the CRC covers the
payload, so a genuine
repetition of a message only matches after the 8-bit sequence number has wrapped, which at a
vehicle's rates takes seconds -- longer than the ``window_s`` a copy is remembered (two links'
latencies differ by far less).  Memory is bounded: at most ``per_source`` keys per
(sysid, compid) and at most ``max_sources`` sources, the oldest forgotten first.

Pure: bytes and times in, booleans out.
"""

from __future__ import annotations

from collections import OrderedDict

FrameKey = tuple[int, int, int, int, bytes]  # sysid, compid, seq, msgid, crc (+ signature)


def frame_key(frame: bytes) -> FrameKey | None:
    """The identity of a MAVLink 1 or 2 frame, or None when ``frame`` is not one."""
    if len(frame) >= 12 and frame[0] == 0xFD:
        n = frame[1]
        if len(frame) < 12 + n:
            return None
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        # A signed frame's identity includes its signature: a copy with another signature is not the
        # same frame (it may be a forgery of an accepted one, and must meet the signature check).
        tail = 12 + n + (13 if frame[2] & 0x01 else 0)
        return frame[5], frame[6], frame[4], msgid, bytes(frame[10 + n : tail])
    if len(frame) >= 8 and frame[0] == 0xFE:
        n = frame[1]
        if len(frame) < 8 + n:
            return None
        return frame[3], frame[4], frame[2], frame[5], bytes(frame[6 + n : 8 + n])
    return None


class DuplicateFilter:
    """Remembers the frames accepted in the last ``window_s`` seconds; see the module docstring."""

    def __init__(self, window_s: float = 1.0, per_source: int = 256, max_sources: int = 1024) -> None:
        self.window_s = window_s
        self.per_source = per_source
        self.max_sources = max_sources
        self._recent: OrderedDict[tuple[int, int], OrderedDict[FrameKey, tuple[float, str]]] = OrderedDict()

    def seen(self, key: FrameKey, now: float) -> str | None:
        """The link that carried an identical frame accepted less than ``window_s`` ago, or None."""
        recent = self._recent.get(key[:2])
        if recent is None:
            return None
        entry = recent.get(key)
        return entry[1] if entry is not None and now - entry[0] <= self.window_s else None

    def add(self, key: FrameKey, now: float, link: str = "") -> None:
        src = key[:2]
        recent = self._recent.get(src)
        if recent is None:
            recent = self._recent[src] = OrderedDict()
            while len(self._recent) > self.max_sources:
                self._recent.popitem(last=False)
        recent[key] = (now, link)
        recent.move_to_end(key)
        while len(recent) > self.per_source or (
            recent and now - next(iter(recent.values()))[0] > self.window_s
        ):
            recent.popitem(last=False)
