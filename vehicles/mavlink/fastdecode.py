"""A fast decoder for the datagrams the GCS receives most: whole, well-formed MAVLink 2 frames.

Why: at 200 vehicles the GCS receives ~2000 frames a second, and pymavlink's generic path
(``parse_buffer`` -> ``parse_char`` -> ``decode``: a byte buffer grown and sliced per frame, a
CRC object, field reordering computed per message) was the largest single cost per message.
Here everything that depends only on the message id is computed once from the dialect (the
payload's ``struct.Struct``, the permutation from wire order to field order, the array slices,
which fields are strings), and the CRC is one C call (``fastcrc``, the same CRC-16/MCRF4XX that
pymavlink itself uses when it is installed).

Why it cannot change behaviour: it only *accepts* what pymavlink would decode into a message, and
builds the very same object (the dialect's class, through its own ``__init__``, then the same
private attributes pymavlink's ``decode`` sets).  Anything else -- a MAVLink 1 frame, an unknown
message id, a bad CRC, a bad prefix, unknown incompat flags, a truncated frame, trailing bytes --
makes :meth:`FastDecoder.decode` return None for the *whole* datagram, and the caller hands it to
pymavlink exactly as before, so every reject keeps its present counters.  The receive parser
holds no signing key (``vehicles.mavlink.signing`` checks signatures on the raw frame), so a decoded
message is never ``_signed``, as with pymavlink.  ``tests/unit/test_link_fastdecode.py`` compares both
paths on every message of the dialect and on fuzzed datagrams.
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType
from typing import Any

try:  # pymavlink uses it too when present; without it there is no fast path (pymavlink decides)
    from fastcrc.crc16 import mcrf4xx as _crc
except ImportError:  # pragma: no cover - fastcrc is in the [live] extra (and pymavlink uses it)
    _crc = None

MAGIC_V2 = 0xFD
HEADER_V2 = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3)
SIGNED = 0x01
SIGNATURE_LEN = 13


class _Spec:
    """What decoding one message id needs, computed once."""

    __slots__ = ("cls", "extra", "order", "size", "strings", "unpack")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.extra = bytes([cls.crc_extra])
        self.unpack: Callable[[bytes], tuple] = cls.unpacker.unpack
        self.size: int = cls.unpacker.size
        lengths, orders = list(cls.lengths), list(cls.orders)
        sample = cls.unpacker.unpack(bytes(self.size))
        # Per field, in the order of the class's __init__: an index into the unpacked tuple, or a slice (array).
        order: list[int | slice] = []
        if sum(lengths) == len(lengths):
            order = [orders[i] for i in range(len(orders))]
        else:
            for o in orders:
                n, tip = lengths[o], sum(lengths[:o])
                order.append(tip if n == 1 or isinstance(sample[tip], bytes) else slice(tip, tip + n))
        self.order = order
        self.strings = tuple(
            i for i, o in enumerate(order) if isinstance(o, int) and isinstance(sample[o], bytes)
        )

    def fields(self, payload: bytes) -> list[Any]:
        t = self.unpack(payload)
        values = [list(t[o]) if type(o) is slice else t[o] for o in self.order]
        for i in self.strings:
            values[i] = values[i].rstrip(b"\x00")
        return values


class FastDecoder:
    """Decodes a datagram of whole known MAVLink 2 frames like pymavlink would, or says None."""

    def __init__(self, dialect: ModuleType) -> None:
        self.dialect = dialect
        self.header = dialect.MAVLink_header
        self.specs: dict[int, _Spec] = {msgid: _Spec(cls) for msgid, cls in dialect.mavlink_map.items()}
        self.enabled = _crc is not None and not getattr(dialect, "MAVLINK_IGNORE_CRC", False)

    def decode(self, data: bytes) -> list[Any] | None:
        """Every message of ``data``, or None when any byte of it is not a plain known MAVLink 2 frame."""
        if not self.enabled:
            return None
        out = []
        end, i, specs = len(data), 0, self.specs
        while i < end:
            if end - i < HEADER_V2 + 2 or data[i] != MAGIC_V2:
                return None
            mlen, iflags = data[i + 1], data[i + 2]
            if iflags & ~SIGNED:
                return None
            body = i + HEADER_V2 + mlen  # where the CRC starts
            stop = body + 2 + (SIGNATURE_LEN if iflags else 0)
            if stop > end:
                return None
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            spec = specs.get(msgid)
            if spec is None:
                return None
            crc = data[body] | data[body + 1] << 8
            if _crc(spec.extra, _crc(data[i + 1 : body], 0xFFFF)) != crc:
                return None
            payload = data[i + HEADER_V2 : body]
            if len(payload) != spec.size:
                payload = (payload + bytes(spec.size - len(payload)))[
                    : spec.size
                ]  # MAVLink 2 trims trailing zeros
            try:
                m = spec.cls(*spec.fields(payload))
            except Exception:  # noqa: BLE001 - pymavlink turns this into BAD_DATA; let it
                return None
            msgbuf = bytearray(data[i:stop])
            m._signed = False
            m._msgbuf = msgbuf
            m._payload = msgbuf[6 : body - i]
            m._crc = crc
            m._header = self.header(msgid, iflags, data[i + 3], mlen, data[i + 4], data[i + 5], data[i + 6])
            out.append(m)
            i = stop
        return out
