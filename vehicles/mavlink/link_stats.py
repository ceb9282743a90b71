"""The link's counters: what it received, dropped, verified and sent, per reason.

Read by the status view, summary.json, the bench and the tests; every drop the link makes has its own
counter here, so a refused frame is never silent.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class LinkStats:
    """Counters the status view, the bench and the tests read."""

    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_bytes: int = 0
    dropped_bad: int = 0  # garbage, bad CRC, truncated frames
    dropped_hijack: int = 0  # same sysid from a second address
    dropped_own: int = 0  # echoes of our own sysid
    unknown_messages: int = 0  # well-formed but not in the dialect
    handler_errors: int = 0
    tx_messages: int = 0
    tx_no_address: int = 0  # sends to a sysid never heard
    hijack_warnings: int = 0
    signing_enabled: bool = False
    verified: int = 0  # frames whose signature we checked and found good and fresh
    unsigned_allowed: int = 0  # unsigned, on the allow-list (with a key)
    unverified: int = 0  # no key: nothing checked
    unverified_signed: int = 0  # no key, and the frame was signed: NOT verified (pymavlink trap c)
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    rejected_replay: int = 0
    redacted: int = 0  # SETUP_SIGNING frames kept out of the tlog
    unknown_ids_unlogged: int = 0  # unknown message ids past MAX_UNKNOWN_LOGGED
    tlog_unknown_skipped: int = 0  # unknown or allowed-unsigned frames past UNKNOWN_TLOG_PER_S
    log_lines_suppressed: int = 0
    duplicates_dropped: int = 0  # the second copy of a frame heard on another link (or twice)
    route_losses: int = 0  # a route fell silent while another still carried the vehicle
    tx_dropped_backlog: int = 0  # frames a serial line could not take in time (its buffer was full)
    tx_dropped_disconnected: int = 0  # frames for a TCP link while it was not connected
    tcp_reconnects: int = 0  # TCP links that dropped (each is connected again)
    per_sysid_rx: dict[int, int] = field(default_factory=dict)
