"""The fast decoder (vehicles/mavlink/fastdecode.py) against pymavlink: same messages, same rejects, same counters.

Every received frame passes through it, so it is checked two ways:

* on every message of the dialect (encoded by pymavlink, with ordinary and all-zero field values
  -- MAVLink 2 trims trailing zeros -- signed and unsigned): the fast decoder gives exactly the
  object pymavlink's ``parse_buffer`` gives (class, fields, header, buffers, CRC);
* on 20 000 hostile datagrams (``tests/support/mav_fuzz.py``: extreme values, unknown ids, bit flips,
  truncation, lying lengths and flags, MAVLink 1, signature claims, garbage) fed to two links
  alike in all but the decoder, with and without a signing key: the same messages reach the
  handlers, the same frames reach the tlog, and every counter of the link and the signing
  check is equal.
"""

from __future__ import annotations

import random
from typing import Any

import pytest
from mav_fuzz import Fuzzer

from vehicles.mavlink.dialect import load
from vehicles.mavlink.fastdecode import FastDecoder
from vehicles.mavlink.link import MavLink
from vehicles.mavlink.signing import MSGID_SETUP_SIGNING, Signing, parse_frame, redact

pytestmark = pytest.mark.unit

d = load()
KEY = bytes(range(1, 33))


def rep(m: Any) -> str:
    """Everything a message object holds, comparable (NaN compares by its repr)."""
    fields = {
        k: (vars(v) if k == "_header" else bytes(v) if isinstance(v, bytearray) else v)
        for k, v in vars(m).items()
    }
    return f"{type(m).__name__} {sorted(fields.items())!r}"


def slow(data: bytes) -> list[Any]:
    p = d.MAVLink(None, srcSystem=255, srcComponent=190)
    p.robust_parsing = True
    return p.parse_buffer(data) or []


def encoder(sysid: int, signed: bool) -> Any:
    enc = d.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if signed:
        enc.signing.secret_key = KEY
        enc.signing.sign_outgoing = True
        enc.signing.link_id = 3
        enc.signing.timestamp = 123456789
    return enc


@pytest.mark.parametrize("signed", [False, True])
@pytest.mark.parametrize("zeros", [False, True])
def test_every_message_of_the_dialect_decodes_as_pymavlink_does(signed: bool, zeros: bool) -> None:
    fz = Fuzzer(7)
    fast = FastDecoder(d)
    assert fast.enabled
    checked = 0
    for msgid, cls in sorted(d.mavlink_map.items()):
        for _ in range(3):
            msg = fz.message(msgid)
            if zeros:
                for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
                    v = getattr(msg, name)
                    setattr(
                        msg,
                        name,
                        b"" if isinstance(v, (bytes, str)) else [0] * len(v) if isinstance(v, list) else 0,
                    )
                if hasattr(msg, "_text_raw"):
                    msg._text_raw = b""
            try:
                frame = bytes(msg.pack(encoder(random.randrange(1, 255), signed)))
            except Exception:  # noqa: BLE001, S112 - an extreme value the wire type cannot hold: draw again
                continue
            ours, theirs = fast.decode(frame), slow(frame)
            assert ours is not None, cls.msgname
            assert [rep(m) for m in ours] == [rep(m) for m in theirs], cls.msgname
            checked += 1
    assert checked >= 2 * len(d.mavlink_map)


def test_what_it_declines_pymavlink_rejects_or_it_is_not_plain_mavlink2() -> None:
    fz = Fuzzer(11)
    fast = FastDecoder(d)
    declined = accepted = 0
    for data in fz.datagrams(5000):
        ours = fast.decode(data)
        theirs = slow(data)
        if ours is None:
            declined += 1
            continue
        accepted += 1
        assert [rep(m) for m in ours] == [rep(m) for m in theirs]
    assert declined > 500 and accepted > 2500


class Side:
    """One link and what came out of it."""

    def __init__(self, fast: bool, key: bytes | None) -> None:
        self.t = 1000.0
        self.link = MavLink(
            d,
            sysid=255,
            compid=190,
            clock=lambda: self.t,
            signing=Signing(key, clock=lambda: 0.0) if key else Signing(None),
            fast_decode=fast,
        )
        self.link.recorder = self
        self.tlog: list[bytes] = []
        self.got: list[str] = []
        self.unsigned: list[str] = []
        self.link.add_handler(lambda m: self.got.append(rep(m)))
        self.link.add_handler(lambda m: self.unsigned.append(rep(m)), unsigned=True)

    def write(self, frame: bytes) -> None:
        self.tlog.append(bytes(frame))

    def counters(self) -> dict:
        return {**vars(self.link.stats), "signing": vars(self.link.signing.stats)}


def signed_datagrams(fz: Fuzzer, n: int) -> list[bytes]:
    """Hostile datagrams, and genuine signed frames among them (some replayed, some tampered)."""
    rng = random.Random(5)
    encs = {s: encoder(s, True) for s in (1, 2, 3)}
    out: list[bytes] = []
    for data in fz.datagrams(n):
        out.append(data)
        if rng.random() < 0.4:
            enc = encs[rng.choice((1, 2, 3))]
            enc.signing.timestamp += rng.choice((1, 1, 1, -5))
            frame = bytearray(fz.frame() and fz.message().pack(enc))
            enc.seq = (enc.seq + 1) % 256
            if rng.random() < 0.1:
                frame[rng.randrange(len(frame))] ^= 1
            out.append(bytes(frame))
            if rng.random() < 0.05:
                out.append(bytes(frame))  # a replay
    return out


@pytest.mark.parametrize("key", [None, KEY], ids=["no key", "key"])
def test_twenty_thousand_hostile_datagrams_same_outcome_as_pymavlink(key: bytes | None) -> None:
    fz = Fuzzer(2026, sysids=(1, 2, 3, 4, 5))
    datagrams = signed_datagrams(fz, 20_000) if key else list(fz.datagrams(20_000))
    sides = Side(True, key), Side(False, key)
    rng = random.Random(3)
    for data in datagrams:
        addr = ("127.0.0.1", 14550 + rng.randrange(3))
        for s in sides:
            s.t += 0.01
            s.link.on_datagram(data, addr, "udp test")
    fast, ref = sides
    assert fast.counters() == ref.counters()
    assert fast.got == ref.got
    assert fast.unsigned == ref.unsigned
    assert fast.tlog == ref.tlog
    assert ref.link.stats.rx_messages > 500 and ref.link.stats.dropped_bad > 500


def test_the_byte_level_signing_shortcuts_agree_with_parse_frame() -> None:
    """``redact`` and the no-key verdict read the bytes directly; parse_frame is the reference."""
    fz = Fuzzer(99)
    setup = d.MAVLink_setup_signing_message(1, 1, bytes(32), 0)
    samples = list(fz.datagrams(5000)) + [bytes(setup.pack(encoder(7, s))) for s in (False, True)]
    samples += [x[:n] for x in samples[:300] for n in (0, 1, 5, 6, 11, 12, 13, 24, 25)]
    nokey = Signing(None)
    for frame in samples:
        f = parse_frame(frame)
        assert redact(frame) == (f is not None and f.msgid == MSGID_SETUP_SIGNING), frame.hex()
        before = nokey.stats.unverified_signed
        nokey.check(frame)
        assert nokey.stats.unverified_signed - before == (1 if f is not None and f.signed else 0), frame.hex()
    assert nokey.stats.unverified == len(samples)
    assert any(redact(x) for x in samples)
