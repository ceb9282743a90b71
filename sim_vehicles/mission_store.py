"""The emulated autopilot's side of the MAVLink mission protocol: it stores an uploaded fence.

PX4 and ArduPilot accept a FENCE mission (MAV_MISSION_TYPE_FENCE) and enforce it on board; so
does the emulator, so a ground station's fence upload, read-back and the vehicle's own breach
action can be tested against it.  Plain missions are refused unless empty (the emulator is flown
offboard), rally points are unsupported.

The vehicle drives an upload: on MISSION_COUNT it asks for item 0 with MISSION_REQUEST_INT, each
MISSION_ITEM_INT in order makes it ask for the next, and the last one is answered with MISSION_ACK;
if an item does not come within ``retry_s`` (simulated seconds) the request is repeated, and after
``max_retries`` the transfer is abandoned (MAV_MISSION_OPERATION_CANCELLED), as PX4's
``MavlinkMissionManager`` does.  A fence that is not a well-formed set of inclusion polygons is
refused (MAV_MISSION_INVALID) and the fence in force is kept.

No sockets here: replies go through the ``send`` callable, encoded with the vehicle's ``mav``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from vehicles.protocols.fence import Polygon, polygons_of
from vehicles.protocols.mission_protocol import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MissionItem

MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR, MAV_MISSION_UNSUPPORTED = 0, 1, 3
MAV_MISSION_NO_SPACE, MAV_MISSION_INVALID, MAV_MISSION_INVALID_SEQUENCE = 4, 5, 13
MAV_MISSION_OPERATION_CANCELLED = 15
MAX_FENCE_ITEMS = 64


@dataclass
class _Upload:
    mission_type: int
    count: int
    peer: tuple[int, int]
    items: list[MissionItem] = field(default_factory=list)
    asked_at: float = 0.0
    retries: int = 0


@dataclass
class MissionStore:
    """Fence items in force and any upload in progress; see the module docstring."""

    mav: Any
    send: Callable[[Any], None]
    on_fence: Callable[[list[Polygon]], None] = lambda polygons: None
    retry_s: float = 0.5
    max_retries: int = 5
    fence_items: list[MissionItem] = field(default_factory=list)
    upload: _Upload | None = None
    refused: int = 0

    # ------------------------------------------------------------------ messages
    def on_count(self, msg: Any, peer: tuple[int, int], now: float) -> None:
        mtype, count = int(msg.mission_type), int(msg.count)
        if mtype == MISSION_TYPE_MISSION and count == 0:
            self._ack(peer, MAV_MISSION_ACCEPTED, mtype)
            return
        if mtype != MISSION_TYPE_FENCE:
            self._ack(peer, MAV_MISSION_UNSUPPORTED, mtype)
            return
        if count > MAX_FENCE_ITEMS:
            self._ack(peer, MAV_MISSION_NO_SPACE, mtype)
            return
        if count == 0:
            self._commit([], peer)
            return
        self.upload = _Upload(mtype, count, peer)
        self._request(0, now)

    def on_item(self, msg: Any, peer: tuple[int, int], now: float) -> None:
        up = self.upload
        if up is None or int(msg.mission_type) != up.mission_type or peer != up.peer:
            return  # not part of a transfer we run: PX4 ignores it too
        seq = int(msg.seq)
        if seq != len(up.items):
            if seq < len(up.items):
                return  # a duplicate of an item we have: wait for the one we asked for
            self.upload = None
            self._ack(peer, MAV_MISSION_INVALID_SEQUENCE, up.mission_type)
            return
        up.items.append(MissionItem.from_message(msg))
        if len(up.items) < up.count:
            self._request(len(up.items), now)
            return
        self.upload = None
        self._commit(up.items, peer)

    def on_request_list(self, msg: Any, peer: tuple[int, int]) -> None:
        mtype = int(msg.mission_type)
        n = len(self.fence_items) if mtype == MISSION_TYPE_FENCE else 0
        self.send(self.mav.mission_count_encode(peer[0], peer[1], n, mtype))

    def on_request_item(self, msg: Any, peer: tuple[int, int]) -> None:
        mtype, seq = int(msg.mission_type), int(msg.seq)
        items = self.fence_items if mtype == MISSION_TYPE_FENCE else []
        if not 0 <= seq < len(items):
            self._ack(peer, MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = items[seq]
        self.send(
            self.mav.mission_item_int_encode(
                peer[0],
                peer[1],
                it.seq,
                it.frame,
                it.command,
                0,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x,
                it.y,
                it.z,
                mtype,
            )
        )

    def on_clear_all(self, msg: Any, peer: tuple[int, int]) -> None:
        mtype = int(msg.mission_type)
        if mtype == MISSION_TYPE_FENCE:
            self.fence_items = []
            self.on_fence([])
        self._ack(peer, MAV_MISSION_ACCEPTED, mtype)

    # ------------------------------------------------------------------ time
    def tick(self, now: float) -> None:
        """Re-ask for a missing item, or give the transfer up."""
        up = self.upload
        if up is None or now - up.asked_at < self.retry_s:
            return
        if up.retries >= self.max_retries:
            self.upload = None
            self._ack(up.peer, MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            return
        up.retries += 1
        self._request(len(up.items), now, retry=True)

    # ------------------------------------------------------------------ internals
    def _request(self, seq: int, now: float, retry: bool = False) -> None:
        up = self.upload
        assert up is not None
        up.asked_at = now
        if not retry:
            up.retries = 0
        self.send(self.mav.mission_request_int_encode(up.peer[0], up.peer[1], seq, up.mission_type))

    def _commit(self, items: list[MissionItem], peer: tuple[int, int]) -> None:
        polygons, problems = polygons_of(items)
        if problems:
            self.refused += 1
            self._ack(peer, MAV_MISSION_INVALID, MISSION_TYPE_FENCE)
            return
        self.fence_items = list(items)
        self.on_fence(polygons)
        self._ack(peer, MAV_MISSION_ACCEPTED, MISSION_TYPE_FENCE)

    def _ack(self, peer: tuple[int, int], result: int, mtype: int) -> None:
        self.send(self.mav.mission_ack_encode(peer[0], peer[1], result, mtype))
