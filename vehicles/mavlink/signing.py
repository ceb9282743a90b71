"""MAVLink 2 message signing, checked by us on the raw frame (both the GCS and the emulator use it).

Why our own check and not pymavlink's: pymavlink 2.4.50's ``MAVLink.check_signature`` has three
traps, each closed here (and each proved closed in ``tests/unit/test_signing.py``):

(a) it stores the frame's timestamp as the stream's replay state *before* comparing the MAC, so
    one forged frame with a far-future timestamp makes every genuine frame after it a "replay";
    here the MAC is compared first and a bad frame touches no state at all;
(b) a frame whose signature is wrong falls through to ``allow_unsigned_callback``, so an
    allow-listed type passes with a bad signature; here the allow-list applies only to frames
    that carry *no* signature -- a signed frame is either verified or rejected;
(c) a receiver with no key decodes signed frames without any check; here a receiver without a
    key says so (:attr:`Verdict.UNVERIFIED`) and nothing downstream may read that as verified.

So the codec is used with ``signing.secret_key = None`` on receive (it only frames and decodes),
and :meth:`Signing.check` decides on the bytes.  On send the codec signs (that part of pymavlink
is correct) with the timestamp we hand it, which follows the spec's rules
(https://mavlink.io/en/guide/message_signing.html): 10 us units since 2015-01-01, at least one
more per frame, never behind the wall clock nor behind the newest verified frame, and saved to
disk at least every :data:`SAVE_PERIOD_S` and on close, so that after a restart neither our own
timestamps nor the streams' replay state go backwards.

The secret is never logged, never put in an exception, and :func:`redact` keeps SETUP_SIGNING
frames (which carry it in clear) out of the tlog.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import os
import secrets
import struct
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from enum import Enum
from pathlib import Path
from typing import Any

from vehicles.mavlink.lograte import LogLimiter

log = logging.getLogger("vehicles.mavlink.signing")

KEY_LEN = 32
SIGNATURE_BLOCK_LEN = 13  # link id (1) + timestamp (6) + signature (6)
IFLAG_SIGNED = 0x01
MAGIC_V2 = 0xFD
HEADER_LEN_V2 = 10
EPOCH_2015 = 1_420_070_400  # the signing epoch, in Unix seconds
TICKS_PER_S = 100_000  # timestamp unit: 10 us
NEW_STREAM_WINDOW = 60 * TICKS_PER_S  # a new stream may start at most one minute behind us
TIMESTAMP_MAX = 2**48 - 1
MAX_STREAMS = 4096  # replay entries kept (only verified frames create one, so only key holders)
SAVE_PERIOD_S = 10.0  # the spec asks for at least once a minute
LOG_PERIOD_S = 10.0  # one log line per (verdict, sysid, message id) per period at most
MSGID_RADIO_STATUS = 109
MSGID_SETUP_SIGNING = 256
DEFAULT_ALLOW_UNSIGNED = frozenset({MSGID_RADIO_STATUS})


class SigningError(ValueError):
    """A key or state file that cannot be used; the message names the file and the reason, never the key."""


class Verdict(str, Enum):
    VERIFIED = "verified"  # signed with our key, fresh
    UNSIGNED_ALLOWED = "unsigned_allowed"  # no signature, type on the narrow allow-list
    UNVERIFIED = "unverified"  # we have no key: nothing is checked, nothing may be trusted
    REJECTED_UNSIGNED = "rejected_unsigned"
    REJECTED_BAD_SIGNATURE = "rejected_bad_signature"
    REJECTED_REPLAY = "rejected_replay"

    @property
    def accepted(self) -> bool:
        return not self.value.startswith("rejected")


@dataclass
class SigningStats:
    """What :meth:`Signing.check` decided, by verdict (summary.json and the emulator's stats)."""

    verified: int = 0
    unsigned_allowed: int = 0
    unverified: int = 0
    unverified_signed: int = 0  # signed frames seen by a receiver without a key (trap c)
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    rejected_replay: int = 0
    log_lines_suppressed: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class FrameFields:
    """The header fields signing needs, read from the raw bytes (not from the decoded message)."""

    signed: bool
    msgid: int
    sysid: int
    compid: int
    link_id: int = 0
    timestamp: int = 0


def now_timestamp(clock: Callable[[], float] = time.time) -> int:
    """The wall clock in signing units (10 us since 2015-01-01)."""
    return max(0, int((clock() - EPOCH_2015) * TICKS_PER_S))


def parse_frame(frame: bytes) -> FrameFields | None:
    """Header fields of one whole frame; None when it is too short to be a frame."""
    if len(frame) >= 6 and frame[0] != MAGIC_V2:  # MAVLink 1: never signed
        return FrameFields(False, frame[5], frame[3], frame[4])
    if len(frame) < HEADER_LEN_V2 + 2:
        return None
    signed = bool(frame[2] & IFLAG_SIGNED)
    msgid = frame[7] | frame[8] << 8 | frame[9] << 16
    if not signed:
        return FrameFields(False, msgid, frame[5], frame[6])
    if len(frame) < HEADER_LEN_V2 + 2 + SIGNATURE_BLOCK_LEN:
        return None
    block = frame[-SIGNATURE_BLOCK_LEN:]
    low, high = struct.unpack("<IH", block[1:7])
    return FrameFields(True, msgid, frame[5], frame[6], block[0], low | high << 32)


def mac(key: bytes, frame_without_signature: bytes) -> bytes:
    """The 48-bit signature: sha256(key + header + payload + crc + link id + timestamp)[:6]."""
    return hashlib.sha256(key + frame_without_signature).digest()[:6]


# ------------------------------------------------------------------------ key files
def generate_key(path: Path) -> None:
    """Write a new random 32-byte key as 64 hex digits, mode 0600; refuses to overwrite."""
    key = secrets.token_bytes(KEY_LEN)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SigningError(f"{path}: already exists; not overwritten (a key in use would be lost)") from None
    except OSError as exc:
        raise SigningError(f"{path}: cannot create: {exc.strerror}") from None
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(key.hex() + "\n")
    os.chmod(path, 0o600)  # whatever the umask did


def load_key(path: Path) -> bytes:
    """The key in ``path`` (64 hex digits, or 32 raw bytes); refuses a file others may read."""
    try:
        st = os.stat(path)
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SigningError(f"--signing-key {path}: cannot read: {exc.strerror}") from None
    if st.st_mode & 0o077:
        raise SigningError(
            f"--signing-key {path}: mode {st.st_mode & 0o777:o} lets others read the key; chmod 600 it"
        )
    text = raw.strip()
    if len(text) == 2 * KEY_LEN:
        try:
            key = bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            raise SigningError(f"--signing-key {path}: 64 characters but not hex digits") from None
    elif len(raw) == KEY_LEN:
        key = raw
    else:
        raise SigningError(
            f"--signing-key {path}: expected 64 hex digits or 32 bytes, found {len(raw)} bytes"
        )
    if key == bytes(KEY_LEN):
        raise SigningError(f"--signing-key {path}: the all-zero key means 'signing off' in SETUP_SIGNING")
    return key


def state_path_for(key_path: Path, sysid: int) -> Path:
    """Where a system's timestamp and replay state are kept: beside its key, one file per sysid."""
    return key_path.with_name(f"{key_path.name}.sysid{sysid}.state.json")


# ------------------------------------------------------------------------ the checker
class Signing:
    """One MAVLink system's signing: the key, our outgoing timestamp, and the replay state of its peers.

    ``key=None`` is a receiver without a key: :meth:`check` accepts everything as
    :attr:`Verdict.UNVERIFIED` (counting signed frames apart) and :meth:`prepare` signs nothing.
    """

    def __init__(
        self,
        key: bytes | None,
        link_id: int = 0,
        allow_unsigned: Iterable[int] = DEFAULT_ALLOW_UNSIGNED,
        state_path: Path | None = None,
        clock: Callable[[], float] = time.time,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if key is not None and len(key) != KEY_LEN:
            raise SigningError(f"signing key: {len(key)} bytes, need {KEY_LEN}")
        if not 0 <= link_id <= 255:
            raise SigningError(f"link_id = {link_id}: must be in 0..255")
        self._key = key
        self.link_id = link_id
        self.allow_unsigned = frozenset(allow_unsigned)
        self.state_path = state_path
        self.clock, self.monotonic = clock, monotonic
        self.stats = SigningStats()
        self.streams: OrderedDict[tuple[int, int, int], int] = OrderedDict()
        self.timestamp = now_timestamp(clock)
        self._last_save = monotonic()
        self._dirty = False
        self._limiter = LogLimiter(LOG_PERIOD_S, clock=monotonic)
        if state_path is not None and key is not None:
            self._load_state()

    def __repr__(self) -> str:  # never the key
        return f"Signing(key={'set' if self._key else 'none'}, link_id={self.link_id}, streams={len(self.streams)})"

    @property
    def enabled(self) -> bool:
        return self._key is not None

    # ------------------------------------------------------------------ send
    def next_timestamp(self) -> int:
        """The timestamp of our next frame: one more than the last, and never behind the clock."""
        self.timestamp = min(TIMESTAMP_MAX, max(self.timestamp + 1, now_timestamp(self.clock)))
        self._dirty = True
        return self.timestamp

    def attach(self, mav: Any) -> None:
        """Make a pymavlink ``MAVLink`` encoder sign what it packs (call :meth:`prepare` before each pack)."""
        if self._key is None:
            mav.signing.sign_outgoing = False
            mav.signing.secret_key = None
            return
        mav.signing.secret_key = self._key
        mav.signing.link_id = self.link_id
        mav.signing.sign_outgoing = True
        mav.signing.allow_unsigned_callback = None

    def prepare(self, mav: Any) -> None:
        """Hand the encoder the timestamp its next frame must carry."""
        if self._key is not None:
            mav.signing.timestamp = self.next_timestamp()
            self.maybe_save()

    # --------------------------------------------------------------- receive
    def check(self, frame: bytes) -> Verdict:
        """The verdict on one whole frame (its bytes as received); counts it and logs (rate-limited)."""
        st = self.stats
        if self._key is None:  # the common case without a key, read straight off the bytes (no FrameFields)
            st.unverified += 1
            if (
                len(frame) >= HEADER_LEN_V2 + 2 + SIGNATURE_BLOCK_LEN
                and frame[0] == MAGIC_V2
                and frame[2] & IFLAG_SIGNED
            ):
                st.unverified_signed += 1  # exactly when parse_frame would say "signed"
            return Verdict.UNVERIFIED
        verdict, fields = self._decide(frame)
        setattr(st, verdict.value, getattr(st, verdict.value) + 1)
        if verdict is Verdict.UNVERIFIED and fields is not None and fields.signed:
            st.unverified_signed += 1
        if verdict is not Verdict.VERIFIED and verdict is not Verdict.UNVERIFIED:
            self._log(verdict, fields)
        return verdict

    def _decide(self, frame: bytes) -> tuple[Verdict, FrameFields | None]:
        fields = parse_frame(frame)
        if self._key is None:
            return Verdict.UNVERIFIED, fields  # trap (c): no key, no claim
        if fields is None:
            return Verdict.REJECTED_BAD_SIGNATURE, None
        if not fields.signed:
            if fields.msgid in self.allow_unsigned:
                return Verdict.UNSIGNED_ALLOWED, fields
            return Verdict.REJECTED_UNSIGNED, fields
        # trap (a): the MAC first; a frame that fails it changes nothing.  trap (b): and no fallback.
        if not hmac.compare_digest(mac(self._key, bytes(frame[:-6])), bytes(frame[-6:])):
            return Verdict.REJECTED_BAD_SIGNATURE, fields
        stream = (fields.sysid, fields.compid, fields.link_id)
        last = self.streams.get(stream)
        if last is not None:
            if fields.timestamp <= last:
                return Verdict.REJECTED_REPLAY, fields
        elif fields.timestamp + NEW_STREAM_WINDOW < self.timestamp:
            return Verdict.REJECTED_REPLAY, fields
        self.streams[stream] = fields.timestamp
        self.streams.move_to_end(stream)
        while len(self.streams) > MAX_STREAMS:
            self.streams.popitem(last=False)
        self.timestamp = max(self.timestamp, fields.timestamp)
        self._dirty = True
        self.maybe_save()
        return Verdict.VERIFIED, fields

    def _log(self, verdict: Verdict, fields: FrameFields | None) -> None:
        sysid = fields.sysid if fields else -1
        msgid = fields.msgid if fields else -1
        if not self._limiter.allow((verdict.value, sysid, msgid)):
            self.stats.log_lines_suppressed += 1
            return
        level = logging.INFO if verdict is Verdict.UNSIGNED_ALLOWED else logging.WARNING
        log.log(
            level,
            "signing: %s frame, message id %d from sysid %d (%d so far; repeats quiet for %.0f s)",
            verdict.value,
            msgid,
            sysid,
            getattr(self.stats, verdict.value),
            LOG_PERIOD_S,
        )

    # ----------------------------------------------------------------- state
    def _load_state(self) -> None:
        path = self.state_path
        assert path is not None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return
        except (OSError, ValueError) as exc:
            raise SigningError(
                f"signing state {path}: unreadable ({exc}); move it away to start afresh "
                f"(replays of older traffic would then pass for a minute)"
            ) from None
        try:
            stored = int(data["timestamp"])
            streams = {
                tuple(int(x) for x in k.split(",")): int(v) for k, v in data.get("streams", {}).items()
            }
        except (KeyError, TypeError, ValueError) as exc:
            raise SigningError(f"signing state {path}: malformed ({exc!r})") from None
        self.timestamp = max(self.timestamp, stored + 1)
        for k, v in sorted(streams.items(), key=lambda kv: kv[1])[-MAX_STREAMS:]:
            if len(k) == 3:
                self.streams[k] = v  # type: ignore[index]

    def maybe_save(self) -> None:
        if self._dirty and self.monotonic() - self._last_save >= SAVE_PERIOD_S:
            self.save()

    def save(self) -> None:
        """Write the timestamp and replay state atomically (no-op without a key or a path)."""
        self._last_save = self.monotonic()
        if self.state_path is None or self._key is None:
            return
        data = {
            "timestamp": self.timestamp,
            "streams": {f"{s},{c},{k}": ts for (s, c, k), ts in self.streams.items()},
        }
        tmp = self.state_path.with_name(self.state_path.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump(data, fh)
            os.replace(tmp, self.state_path)
            self._dirty = False
        except OSError as exc:
            log.error(
                "signing state %s: cannot save (%s); a restart may accept replays for a minute",
                self.state_path,
                exc.strerror,
            )

    # ------------------------------------------------------------ SETUP_SIGNING
    def setup_signing_message(self, dialect: Any, target_system: int, target_component: int = 1) -> Any:
        """SETUP_SIGNING carrying our key and timestamp (only for a link the operator marked trusted)."""
        if self._key is None:
            raise SigningError("SETUP_SIGNING needs a key")
        return dialect.MAVLink_setup_signing_message(
            target_system, target_component, list(self._key), self.next_timestamp()
        )

    def rekey(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Take a key provisioned by SETUP_SIGNING (None or all zeros: signing off); replay state restarts."""
        if key is not None and (len(key) != KEY_LEN or key == bytes(KEY_LEN)):
            key = None
        self._key = key
        self.streams.clear()
        self.timestamp = max(self.timestamp, min(TIMESTAMP_MAX, int(initial_timestamp)))
        self._dirty = True
        self.save()


def redact(frame: bytes) -> bool:
    """Whether a frame must stay out of the tlog and every log: SETUP_SIGNING carries the key in clear.

    Read off the bytes like :func:`parse_frame` (every frame we receive and send passes here): a
    MAVLink 1 frame's one-byte id is never 256, and a frame parse_frame cannot read is not redacted.
    """
    if len(frame) < HEADER_LEN_V2 + 2 or frame[0] != MAGIC_V2:
        return False
    if frame[2] & IFLAG_SIGNED and len(frame) < HEADER_LEN_V2 + 2 + SIGNATURE_BLOCK_LEN:
        return False
    return (frame[7] | frame[8] << 8 | frame[9] << 16) == MSGID_SETUP_SIGNING


def message_ids(dialect: Any, names: Iterable[str]) -> frozenset[int]:
    """Message names (``RADIO_STATUS``) to ids in ``dialect``; unknown names raise SigningError."""
    ids = set()
    by_name = {cls.msgname: msgid for msgid, cls in dialect.mavlink_map.items()}
    for name in names:
        if name not in by_name:
            raise SigningError(f"gcs.signing.allow_unsigned: {name!r} is not a message of the dialect")
        if by_name[name] == MSGID_SETUP_SIGNING:
            raise SigningError("gcs.signing.allow_unsigned: SETUP_SIGNING may never be accepted unsigned")
        ids.add(by_name[name])
    return frozenset(ids)
