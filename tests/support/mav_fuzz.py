"""A structure-aware generator of hostile MAVLink datagrams, for the fuzz tests and ``bench/bench_fuzz.py``.

Why structure-aware: random bytes die at the first CRC check, so they never reach a message
handler.  Here most datagrams are *valid* frames (right length, right CRC) of every message the
dialect defines, whose fields carry the values handlers trip over -- NaN, +-inf, float32 extremes,
the limits of every integer type, target ids of other systems, strings that are not UTF-8 -- and
the rest are frames of ids the dialect does not know, frames that lie about their length or flags,
truncated or bit-flipped frames, MAVLink 1, frames claiming a signature, and plain garbage.

``Fuzzer(seed)`` is deterministic; :func:`hypothesis_datagrams` is the same generator driven by
Hypothesis (so a failure shrinks to a small seed).  :func:`load_corpus` reads the committed seed
corpus (``tests/support/fuzz_corpus/*.hex``: one datagram per line as hex, ``#`` comments).
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from vehicles.mavlink.dialect import load

CORPUS_DIR = Path(__file__).resolve().parent / "fuzz_corpus"

F32_MAX = 3.4028234663852886e38
FLOATS = [
    math.nan,
    math.inf,
    -math.inf,
    0.0,
    -0.0,
    F32_MAX,
    -F32_MAX,
    1e-45,
    1e30,
    -1e30,
    1.0,
    -1.0,
    1e7,
    90.0,
    -180.0,
]
DOUBLES = FLOATS + [1e300, -1e300, 5e-324]
INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
TARGET_FIELDS = {"target_system", "target_component"}
KINDS = (
    ("valid", 60),
    ("several", 8),
    ("unknown_id", 8),
    ("mutated", 12),
    ("mavlink1", 4),
    ("signed_flag", 4),
    ("garbage", 4),
)


class Fuzzer:
    """Hostile datagrams as sysids ``sysids`` (default: any), toward systems ``targets``."""

    def __init__(
        self,
        seed: int,
        sysids: Sequence[int] = tuple(range(1, 255)),
        targets: Sequence[int] = (0, 1, 2, 3, 255),
    ) -> None:
        self.rng = random.Random(seed)
        self.d = load()
        self.sysids, self.targets = list(sysids), list(targets)
        self.types = sorted(self.d.mavlink_map.items())
        self.known_ids = set(self.d.mavlink_map)
        self.codecs: dict[int, Any] = {}
        self.kinds = [k for k, w in KINDS for _ in range(w)]

    # ------------------------------------------------------------ values
    def _scalar(self, ftype: str, name: str) -> Any:
        r = self.rng
        if name in TARGET_FIELDS and r.random() < 0.7:
            return r.choice(self.targets)
        if ftype == "float":
            return r.choice(FLOATS) if r.random() < 0.8 else r.uniform(-1e6, 1e6)
        if ftype == "double":
            return r.choice(DOUBLES) if r.random() < 0.8 else r.uniform(-1e9, 1e9)
        lo, hi = INT_RANGES[ftype.replace("_mavlink_version", "")]
        return r.choice((lo, hi, 0, 1, min(hi, 2), max(lo, -1), r.randint(lo, hi)))

    def _value(self, ftype: str, name: str, length: int) -> Any:
        r = self.rng
        if ftype == "char":
            n = r.randint(0, max(1, length))
            return bytes(r.choice((0x00, 0xFF, 0x80, 0x41, r.randrange(256))) for _ in range(n))
        if length:
            return [self._scalar(ftype, name) for _ in range(length)]
        return self._scalar(ftype, name)

    def message(self, msgid: int | None = None) -> Any:
        """A message of ``msgid`` (default: any the dialect has) with extreme field values."""
        if msgid is None:
            msgid, cls = self.rng.choice(self.types)
        else:
            cls = self.d.mavlink_map[msgid]
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        values = [self._value(t, n, lengths.get(n, 0)) for n, t in zip(cls.fieldnames, cls.fieldtypes)]
        return cls(*values)

    # ------------------------------------------------------------ frames
    def _codec(self, sysid: int) -> Any:
        c = self.codecs.get(sysid)
        if c is None:
            c = self.codecs[sysid] = self.d.MAVLink(
                None, srcSystem=sysid, srcComponent=self.rng.choice((1, 0, 190))
            )
        return c

    def frame(self, msg: Any | None = None, mavlink1: bool = False) -> bytes:
        """One valid frame (right CRC) of ``msg`` or of a fresh extreme message."""
        for _ in range(20):
            m = msg if msg is not None else self.message()
            codec = self._codec(self.rng.choice(self.sysids))
            try:
                buf = bytes(m.pack(codec, force_mavlink1=mavlink1))
            except (struct.error, OverflowError, ValueError, TypeError):
                msg = None  # a value that does not fit the wire type: draw again
                continue
            codec.seq = (codec.seq + 1) % 256
            return buf
        return b"\xfd\x00"

    def unknown_frame(self) -> bytes:
        """A MAVLink 2 frame of an id the dialect does not define (the receiver cannot check its CRC)."""
        r = self.rng
        while True:
            msgid = r.choice((r.randrange(2**24), r.randrange(256), 2**24 - 1, 300 + r.randrange(10000)))
            if msgid not in self.known_ids:
                break
        n = r.randrange(256)
        header = struct.pack(
            "<BBBBBBBHB",
            0xFD,
            n,
            0,
            0,
            r.randrange(256),
            r.choice(self.sysids),
            1,
            msgid & 0xFFFF,
            msgid >> 16,
        )
        return header + bytes(r.randrange(256) for _ in range(n)) + struct.pack("<H", r.randrange(2**16))

    def mutated(self) -> bytes:
        r = self.rng
        buf = bytearray(self.frame())
        how = r.randrange(5)
        if how == 0 and len(buf) > 1:
            return bytes(buf[: r.randrange(1, len(buf))])  # truncated
        if how == 1:
            i = r.randrange(len(buf))
            buf[i] ^= 1 << r.randrange(8)  # one bit flipped (CRC now wrong, or a header lie)
        elif how == 2 and len(buf) > 1:
            buf[1] = r.randrange(256)  # the length field lies
        elif how == 3 and len(buf) > 2:
            buf[2] = r.randrange(256)  # unknown incompat flags
        else:
            buf += bytes(r.randrange(256) for _ in range(r.randrange(1, 40)))  # trailing junk
        return bytes(buf)

    def signed_flag(self) -> bytes:
        """A frame that claims a signature: flag set, 13 random bytes appended, CRC recomputed or not."""
        buf = bytearray(self.frame())
        if buf[0] != 0xFD or len(buf) < 12:
            return bytes(buf)
        buf[2] |= 1
        msgid = buf[7] | buf[8] << 8 | buf[9] << 16
        if self.rng.random() < 0.8:  # a right CRC, so the frame reaches the signature check
            crc = self.d.x25crc(bytes(buf[1:-2]))
            crc.accumulate(struct.pack("B", self.d.mavlink_map[msgid].crc_extra))
            buf[-2:] = struct.pack("<H", crc.crc)
        return bytes(buf) + bytes(self.rng.randrange(256) for _ in range(13))

    def datagram(self) -> bytes:
        kind = self.rng.choice(self.kinds)
        if kind == "valid":
            return self.frame()
        if kind == "several":
            return b"".join(self.frame() for _ in range(self.rng.randint(2, 6)))
        if kind == "unknown_id":
            return self.unknown_frame()
        if kind == "mutated":
            return self.mutated()
        if kind == "mavlink1":
            return self.frame(mavlink1=True)
        if kind == "signed_flag":
            return self.signed_flag()
        return bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(0, 300)))

    def datagrams(self, n: int) -> Iterator[bytes]:
        for _ in range(n):
            yield self.datagram()


def source_sysid(data: bytes) -> int:
    """The sysid a datagram claims (its first frame's header), 0 when it has none."""
    if len(data) >= 6 and data[0] == 0xFD:
        return data[5]
    if len(data) >= 4 and data[0] == 0xFE:
        return data[3]
    return 0


def load_corpus(directory: Path = CORPUS_DIR) -> list[bytes]:
    """The committed seed corpus: every ``*.hex`` file, one datagram per line, ``#`` starts a comment."""
    out = []
    for path in sorted(directory.glob("*.hex")):
        for line in path.read_text().splitlines():
            text = line.split("#", 1)[0].strip()
            if text:
                out.append(bytes.fromhex(text))
    return out


def hypothesis_datagrams(max_size: int = 40):
    """A Hypothesis strategy: lists of datagrams from a :class:`Fuzzer` whose seed Hypothesis draws."""
    from hypothesis import strategies as st

    @st.composite
    def draw(draw_fn) -> list[bytes]:
        seed = draw_fn(st.integers(0, 2**32 - 1))
        n = draw_fn(st.integers(1, max_size))
        return list(Fuzzer(seed).datagrams(n))

    return draw()


# ------------------------------------------------------------------ a sender process
def send(
    to: tuple[str, int],
    count: int,
    seed: int,
    rate: float,
    ports: int = 8,
    sysids: Sequence[int] = tuple(range(4, 255)),
    hijack_share: float = 0.05,
    corpus: bool = True,
) -> dict[str, Any]:
    """Send ``count`` datagrams to ``to`` at about ``rate`` per second from ``ports`` sockets.

    Each non-flown sysid always speaks from one of our ports (as a real stray vehicle would);
    ``hijack_share`` of the datagrams carry the sysids 1..3 of the flown vehicles instead.
    """
    import socket
    import time

    socks = []
    for _ in range(ports):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
    stray, hijack = Fuzzer(seed, sysids=sysids), Fuzzer(seed + 1, sysids=(1, 2, 3))
    sent = errors = 0
    start = time.monotonic()
    pending = load_corpus() if corpus else []
    rng = random.Random(seed)
    while sent < count:
        batch = []
        for _ in range(min(200, count - sent)):
            if pending:
                batch.append(pending.pop())
            elif rng.random() < hijack_share:
                batch.append(hijack.datagram())
            else:
                batch.append(stray.datagram())
        for data in batch:
            sock = socks[source_sysid(data) % ports]
            try:
                sock.sendto(data, to)
            except (BlockingIOError, OSError):
                errors += 1
            sent += 1
        ahead = sent / rate - (time.monotonic() - start)
        if ahead > 0:
            time.sleep(ahead)  # pacing the sender, not synchronising a test
    elapsed = time.monotonic() - start
    for s in socks:
        s.close()
    return {
        "sent": sent,
        "send_errors": errors,
        "seconds": round(elapsed, 3),
        "rate": round(sent / elapsed, 1),
    }


def main(argv: Sequence[str] | None = None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(description="send structure-aware hostile MAVLink datagrams")
    p.add_argument("--to", required=True, metavar="HOST:PORT")
    p.add_argument("--count", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--rate", type=float, default=2000.0, help="datagrams per second")
    p.add_argument("--hijack-share", type=float, default=0.05, help="share carrying the flown sysids 1..3")
    p.add_argument("--no-corpus", action="store_true", help="do not start with the committed corpus")
    p.add_argument("--report", type=Path)
    a = p.parse_args(argv)
    host, port = a.to.rsplit(":", 1)
    out = send(
        (host, int(port)), a.count, a.seed, a.rate, hijack_share=a.hijack_share, corpus=not a.no_corpus
    )
    text = json.dumps(out)
    if a.report is not None:
        a.report.write_text(text)
    print(text, flush=True)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
