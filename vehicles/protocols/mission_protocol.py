"""The MAVLink mission protocol, ground side: upload and download a list of items of one mission type.

Used for the on-board fence (``MAV_MISSION_TYPE_FENCE``), so the vehicles carry the mission's limits
themselves; the same code serves plain missions and rally points.  The protocol
(mavlink.io/en/services/mission.html), as PX4 and ArduPilot implement it:

* upload: we send MISSION_COUNT; the vehicle asks for each item with MISSION_REQUEST_INT (older
  stacks: MISSION_REQUEST) and ends with MISSION_ACK.  The vehicle drives the transfer; we answer
  whatever it asks for, and re-send the count while it has asked for nothing yet;
* download: MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT
  for each item, then our MISSION_ACK.

Every wait is registered before the send that provokes the answer (:class:`vehicles.protocols.commands.Requester`),
every request is retried, and failures are typed (:class:`MissionError` with the vehicle's
MAV_MISSION_RESULT when it gave one).
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass

from vehicles.protocols import deadlines
from vehicles.protocols.commands import Requester
from vehicles.protocols.exchange import ask

log = logging.getLogger("gcs.mission_protocol")

MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY = 0, 1, 2
MISSION_TYPE_NAMES = {0: "mission", 1: "fence", 2: "rally"}
MAV_MISSION_ACCEPTED = 0
MISSION_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "ERROR",
    2: "UNSUPPORTED_FRAME",
    3: "UNSUPPORTED",
    4: "NO_SPACE",
    5: "INVALID",
    6: "INVALID_PARAM1",
    7: "INVALID_PARAM2",
    8: "INVALID_PARAM3",
    9: "INVALID_PARAM4",
    10: "INVALID_PARAM5_X",
    11: "INVALID_PARAM6_Y",
    12: "INVALID_PARAM7",
    13: "INVALID_SEQUENCE",
    14: "DENIED",
    15: "OPERATION_CANCELLED",
}


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, without the addressing: what is compared after a read-back."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # latitude, degE7 (or local x * 1e4)
    y: int = 0  # longitude, degE7
    z: float = 0.0
    autocontinue: int = 1

    @classmethod
    def from_message(cls, m: object) -> MissionItem:
        return cls(
            seq=int(m.seq),
            frame=int(m.frame),
            command=int(m.command),  # type: ignore[attr-defined]
            param1=float(m.param1),
            param2=float(m.param2),  # type: ignore[attr-defined]
            param3=float(m.param3),
            param4=float(m.param4),  # type: ignore[attr-defined]
            x=int(m.x),
            y=int(m.y),
            z=float(m.z),
            autocontinue=int(m.autocontinue),  # type: ignore[attr-defined]
        )


class MissionError(Exception):
    """A transfer that did not complete: ``sysid``, ``mission_type`` and the vehicle's ``result``."""

    def __init__(
        self, sysid: int, mission_type: int, result: int | None, detail: str, unconfirmed: bool = False
    ) -> None:
        self.sysid, self.mission_type, self.result = sysid, mission_type, result
        # every item was sent and asked for, only the final MISSION_ACK never came: the vehicle may well
        # hold the whole transfer (PX4 and the emulator ignore a repeated last item once they have
        # committed it, so a lost final ACK is never sent again); a read-back decides
        self.unconfirmed = unconfirmed
        kind = MISSION_TYPE_NAMES.get(mission_type, str(mission_type))
        what = f" ({MISSION_RESULT_NAMES.get(result, result)})" if result is not None else ""
        super().__init__(f"sysid {sysid}: {kind} transfer failed{what}: {detail}")


def _item_message(req: Requester, sysid: int, compid: int, item: MissionItem, mission_type: int) -> object:
    d = req.link.dialect
    return d.MAVLink_mission_item_int_message(
        sysid,
        compid,
        item.seq,
        item.frame,
        item.command,
        0,
        item.autocontinue,
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        item.x,
        item.y,
        item.z,
        mission_type,
    )


async def upload(
    req: Requester,
    sysid: int,
    items: list[MissionItem],
    mission_type: int,
    compid: int = 1,
    timeout_s: float = 1.0,
    retries: int = 5,
) -> None:
    """Write ``items`` (seq 0..n-1) to the vehicle; returns when it ACKs them, raises :class:`MissionError`.

    The vehicle's requests are queued by a link handler (never missed, even several in one datagram);
    silence for ``timeout_s`` re-sends what we sent last, ``retries`` silences in a row give up.
    """
    if [it.seq for it in items] != list(range(len(items))):
        raise ValueError("mission items must be numbered 0..n-1")
    d = req.link.dialect
    inbox: asyncio.Queue[object] = asyncio.Queue(maxsize=256)
    wanted = {"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"}

    def collect(m: object) -> None:
        if (
            m.get_srcSystem() == sysid
            and m.get_type() in wanted  # type: ignore[attr-defined]
            and int(getattr(m, "mission_type", 0)) == mission_type
            and not inbox.full()
        ):
            inbox.put_nowait(m)

    count = d.MAVLink_mission_count_message(sysid, compid, len(items), mission_type)
    last_sent: object = count
    asked = False
    silent = 0
    req.link.add_handler(collect, sysid=sysid)
    try:
        req.link.send(sysid, count)
        while True:
            try:
                msg = await deadlines.wait_for(inbox.get(), timeout_s)
            except TimeoutError:
                silent += 1
                if silent > retries:
                    last = asked and last_sent is not count and int(last_sent.seq) == len(items) - 1  # type: ignore[attr-defined]
                    raise MissionError(
                        sysid,
                        mission_type,
                        None,
                        f"no MISSION_ACK for the last item after {retries + 1} tries"
                        if last
                        else f"no answer after {retries + 1} tries",
                        unconfirmed=last,
                    ) from None
                req.link.send(sysid, last_sent)
                continue
            silent = 0
            if msg.get_type() == "MISSION_ACK":  # type: ignore[attr-defined]
                if int(msg.type) != MAV_MISSION_ACCEPTED:  # type: ignore[attr-defined]
                    raise MissionError(
                        sysid,
                        mission_type,
                        int(msg.type),  # type: ignore[attr-defined]
                        "the vehicle refused the upload",
                    )
                if asked or not items:
                    return
                continue  # an ACK left over from an earlier transfer: the vehicle will ask for items
            seq = int(msg.seq)  # type: ignore[attr-defined]
            if not 0 <= seq < len(items):
                raise MissionError(
                    sysid, mission_type, None, f"the vehicle asked for item {seq} of {len(items)}"
                )
            asked = True
            last_sent = _item_message(req, sysid, compid, items[seq], mission_type)
            req.link.send(sysid, last_sent)
    finally:
        req.link.remove_handler(collect)


async def download(
    req: Requester, sysid: int, mission_type: int, compid: int = 1, timeout_s: float = 1.0, retries: int = 5
) -> list[MissionItem]:
    """Read the vehicle's items of ``mission_type``; raises :class:`MissionError`."""
    d = req.link.dialect

    def ours(m: object) -> bool:
        return int(getattr(m, "mission_type", 0)) == mission_type

    count_msg = await _ask(
        req,
        sysid,
        d.MAVLink_mission_request_list_message(sysid, compid, mission_type),
        "MISSION_COUNT",
        ours,
        mission_type,
        timeout_s,
        retries,
    )
    items: list[MissionItem] = []
    for seq in range(int(count_msg.count)):
        m = await _ask(
            req,
            sysid,
            d.MAVLink_mission_request_int_message(sysid, compid, seq, mission_type),
            "MISSION_ITEM_INT",
            lambda m, s=seq: ours(m) and int(m.seq) == s,
            mission_type,
            timeout_s,
            retries,
        )
        items.append(MissionItem.from_message(m))
    req.link.send(sysid, d.MAVLink_mission_ack_message(sysid, compid, MAV_MISSION_ACCEPTED, mission_type))
    return items


async def _ask(
    req: Requester,
    sysid: int,
    request: object,
    answer: str,
    match: object,
    mission_type: int,
    timeout_s: float,
    retries: int,
) -> object:
    got = await ask(req, sysid, request, answer, match, timeout_s, retries)  # type: ignore[arg-type]
    if got is None:
        raise MissionError(sysid, mission_type, None, f"no {answer} after {retries + 1} tries")
    return got
