"""Our MAVLink 2 signing check (vehicles.mavlink.signing), frame by frame: pymavlink 2.4.50's three traps closed.

The frames are real MAVLink 2 frames packed by pymavlink's codec with a key (the sender's side,
which pymavlink gets right); the checks are ours.  No sockets: the link tests carry the same
frames over loopback UDP.
"""

from __future__ import annotations

import os
import stat

import pytest
from pymavlink.dialects.v20 import common as dialect

from vehicles.mavlink import signing as sg
from vehicles.mavlink.signing import Signing, SigningError, Verdict

pytestmark = pytest.mark.unit

KEY = bytes(range(1, 33))
WRONG = bytes(range(101, 133))


def packer(key: bytes | None, sysid: int = 1, link_id: int = 0):
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)
    s = Signing(key, link_id=link_id)
    s.attach(mav)

    def pack(msg, timestamp: int | None = None) -> bytes:
        s.prepare(mav)
        if timestamp is not None:
            mav.signing.timestamp = timestamp
        buf = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        return buf

    return pack


def heartbeat():
    return dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)


def radio_status():
    return dialect.MAVLink_radio_status_message(200, 180, 90, 10, 5, 0, 0)


def test_a_genuine_frame_is_verified_and_its_copy_is_a_replay():
    rx = Signing(KEY)
    frame = packer(KEY)(heartbeat())
    assert sg.parse_frame(frame).signed
    assert rx.check(frame) is Verdict.VERIFIED
    assert rx.check(frame) is Verdict.REJECTED_REPLAY
    assert rx.stats.verified == 1 and rx.stats.rejected_replay == 1


def test_trap_a_forged_far_future_timestamp_does_not_poison_the_stream():
    """pymavlink stores the timestamp before the MAC check; a forged frame must change nothing."""
    rx = Signing(KEY)
    good = packer(KEY)
    assert rx.check(good(heartbeat())) is Verdict.VERIFIED
    state_before = dict(rx.streams), rx.timestamp
    forged = packer(WRONG)(heartbeat(), timestamp=sg.TIMESTAMP_MAX - 10)  # same sysid/compid/link id
    assert sg.parse_frame(forged).timestamp == sg.TIMESTAMP_MAX - 10
    assert rx.check(forged) is Verdict.REJECTED_BAD_SIGNATURE
    assert (dict(rx.streams), rx.timestamp) == state_before
    for _ in range(5):  # every genuine frame after the forgery still passes
        assert rx.check(good(heartbeat())) is Verdict.VERIFIED
    assert rx.stats.rejected_bad_signature == 1 and rx.stats.rejected_replay == 0


def test_trap_a_also_on_a_new_stream():
    rx = Signing(KEY)
    forged = packer(WRONG, sysid=7)(heartbeat(), timestamp=sg.TIMESTAMP_MAX - 10)
    assert rx.check(forged) is Verdict.REJECTED_BAD_SIGNATURE
    assert rx.streams == {}
    assert rx.check(packer(KEY, sysid=7)(heartbeat())) is Verdict.VERIFIED


def test_trap_b_badly_signed_allow_listed_type_is_rejected_not_allowed():
    """pymavlink hands a bad signature to allow_unsigned_callback; an allow-listed type then passes."""
    rx = Signing(KEY, allow_unsigned={sg.MSGID_RADIO_STATUS})
    assert rx.check(packer(None)(radio_status())) is Verdict.UNSIGNED_ALLOWED  # no signature: the exception
    assert rx.check(packer(WRONG)(radio_status())) is Verdict.REJECTED_BAD_SIGNATURE
    corrupt = bytearray(packer(KEY)(radio_status()))
    corrupt[-1] ^= 0x55  # a genuine frame with one signature bit flipped
    assert rx.check(bytes(corrupt)) is Verdict.REJECTED_BAD_SIGNATURE
    assert rx.check(packer(None)(heartbeat())) is Verdict.REJECTED_UNSIGNED  # not on the list
    assert rx.stats.unsigned_allowed == 1 and rx.stats.rejected_bad_signature == 2
    assert rx.stats.rejected_unsigned == 1


def test_trap_c_receiver_without_key_never_calls_a_signed_frame_verified():
    rx = Signing(None)
    for key in (KEY, WRONG):
        assert rx.check(packer(key)(heartbeat())) is Verdict.UNVERIFIED
    assert rx.check(packer(None)(heartbeat())) is Verdict.UNVERIFIED
    assert rx.stats.verified == 0 and rx.stats.unverified == 3 and rx.stats.unverified_signed == 2
    assert not rx.enabled


def test_mavlink1_and_short_frames_are_not_signed():
    rx = Signing(KEY)
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    v1 = bytes(heartbeat().pack(mav, force_mavlink1=True))
    assert rx.check(v1) is Verdict.REJECTED_UNSIGNED
    signed = packer(KEY)(heartbeat())
    truncated = bytes([signed[0], 9, 1]) + signed[3:14]  # claims a signature it does not carry
    assert rx.check(truncated) is Verdict.REJECTED_BAD_SIGNATURE
    assert rx.check(b"\xfd") is Verdict.REJECTED_BAD_SIGNATURE


def test_new_stream_more_than_a_minute_behind_is_a_replay():
    rx = Signing(KEY)
    old = packer(KEY, sysid=3)(heartbeat(), timestamp=rx.timestamp - sg.NEW_STREAM_WINDOW - 100)
    assert rx.check(old) is Verdict.REJECTED_REPLAY
    recent = packer(KEY, sysid=4)(heartbeat(), timestamp=rx.timestamp - sg.NEW_STREAM_WINDOW // 2)
    assert rx.check(recent) is Verdict.VERIFIED


def test_streams_are_per_sysid_compid_and_link_id():
    rx = Signing(KEY)
    ts = rx.timestamp + 10
    for sysid, link_id in [(1, 0), (1, 1), (2, 0)]:  # one timestamp, three streams: all fresh
        assert rx.check(packer(KEY, sysid, link_id)(heartbeat(), timestamp=ts)) is Verdict.VERIFIED
    assert set(rx.streams) == {(1, 1, 0), (1, 1, 1), (2, 1, 0)}
    assert rx.check(packer(KEY, 1, 1)(heartbeat(), timestamp=ts)) is Verdict.REJECTED_REPLAY


def test_outgoing_timestamps_grow_follow_the_clock_and_the_newest_verified_frame():
    t = [1.8e9]
    s = Signing(KEY, clock=lambda: t[0])
    a, b = s.next_timestamp(), s.next_timestamp()
    assert b == a + 1
    assert a == sg.now_timestamp(lambda: 1.8e9) + 1
    t[0] -= 3600  # the clock stepped back an hour: never backwards on the wire
    assert s.next_timestamp() == b + 1
    future = packer(KEY, sysid=9)(heartbeat(), timestamp=b + 10_000)
    assert s.check(future) is Verdict.VERIFIED
    assert s.next_timestamp() == b + 10_001


def test_state_persists_across_a_restart(tmp_path):
    path = tmp_path / "k.sysid255.state.json"
    rx = Signing(KEY, state_path=path)
    frames = [packer(KEY, sysid=1)(heartbeat()) for _ in range(3)]
    for f in frames:
        assert rx.check(f) is Verdict.VERIFIED
    sent = rx.next_timestamp()
    rx.save()
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert KEY.hex() not in path.read_text() and str(list(KEY)) not in path.read_text()
    again = Signing(KEY, state_path=path)
    assert again.timestamp > sent  # our timestamps go on from where they were
    assert again.check(frames[-1]) is Verdict.REJECTED_REPLAY  # and captured traffic stays a replay
    assert again.check(frames[0]) is Verdict.REJECTED_REPLAY


def test_state_file_that_is_garbage_is_refused_with_its_name(tmp_path):
    path = tmp_path / "state.json"
    path.write_text("{not json")
    with pytest.raises(SigningError, match="state.json"):
        Signing(KEY, state_path=path)


def test_keygen_writes_32_random_bytes_mode_0600_and_never_overwrites(tmp_path):
    path = tmp_path / "fleet.key"
    sg.generate_key(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    key = sg.load_key(path)
    assert len(key) == 32 and key != bytes(32)
    with pytest.raises(SigningError, match="already exists"):
        sg.generate_key(path)
    assert sg.load_key(path) == key
    other = tmp_path / "other.key"
    sg.generate_key(other)
    assert sg.load_key(other) != key


def test_load_key_refuses_readable_short_and_zero_keys(tmp_path):
    path = tmp_path / "k"
    path.write_text(KEY.hex())
    os.chmod(path, 0o644)
    with pytest.raises(SigningError, match="chmod 600"):
        sg.load_key(path)
    os.chmod(path, 0o600)
    assert sg.load_key(path) == KEY
    path.write_text("abc")
    with pytest.raises(SigningError, match="expected 64 hex digits"):
        sg.load_key(path)
    path.write_text("00" * 32)
    with pytest.raises(SigningError, match="all-zero"):
        sg.load_key(path)
    with pytest.raises(SigningError, match="cannot read"):
        sg.load_key(tmp_path / "missing")


def test_key_never_in_repr_or_messages(tmp_path):
    s = Signing(KEY)
    assert KEY.hex() not in repr(s)
    path = tmp_path / "k"
    path.write_text(KEY.hex())
    os.chmod(path, 0o640)
    with pytest.raises(SigningError) as exc:
        sg.load_key(path)
    assert KEY.hex() not in str(exc.value)


def test_setup_signing_frames_are_redacted_and_never_allowed_unsigned():
    s = Signing(KEY)
    msg = s.setup_signing_message(dialect, 1, 1)
    assert list(msg.secret_key) == list(KEY)
    frame = packer(None)(msg)
    assert sg.redact(frame) and not sg.redact(packer(None)(heartbeat()))
    with pytest.raises(SigningError, match="SETUP_SIGNING"):
        sg.message_ids(dialect, ["SETUP_SIGNING"])
    with pytest.raises(SigningError, match="NO_SUCH"):
        sg.message_ids(dialect, ["NO_SUCH"])
    assert sg.message_ids(dialect, ["RADIO_STATUS"]) == {109}


def test_log_lines_are_rate_limited(caplog):
    t = [0.0]
    rx = Signing(KEY, monotonic=lambda: t[0])
    unsigned = packer(None)(heartbeat())
    with caplog.at_level("WARNING", logger="vehicles.mavlink.signing"):
        for _ in range(1000):
            rx.check(unsigned)
    assert rx.stats.rejected_unsigned == 1000
    assert len(caplog.records) == 1 and rx.stats.log_lines_suppressed == 999
