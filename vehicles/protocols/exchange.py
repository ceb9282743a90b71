"""One request, one awaited answer, sent again on silence: MAVLink's parameter and mission exchanges.

Why its own module: the parameter check (:mod:`gcs.onboard.failsafe_params`) and the mission protocol
(:mod:`vehicles.protocols.mission_protocol`) both ask a vehicle something and wait for one matching message,
where silence (a lost request or a lost answer) is answered by asking again; what each makes of a
vehicle that never answers differs (a missing parameter, a failed transfer), so silence is ``None`` here.
"""

from __future__ import annotations

from collections.abc import Callable

from vehicles.protocols import deadlines
from vehicles.protocols.commands import Requester


async def ask(
    req: Requester,
    sysid: int,
    request: object,
    answer: str,
    match: Callable[[object], bool],
    timeout_s: float,
    retries: int,
) -> object | None:
    """Send ``request`` to ``sysid`` until an ``answer`` satisfying ``match`` comes (``retries`` more tries).

    The waiter is registered before each send, so an answer faster than the send's return is not missed.
    Returns the answer, or None when all ``retries + 1`` tries met silence.
    """
    for _ in range(retries + 1):
        fut = req.expect(sysid, answer, match)  # type: ignore[arg-type]
        try:
            req.link.send(sysid, request)
            return await deadlines.wait_for(fut, timeout_s)
        except TimeoutError:
            continue
        finally:
            fut.cancel()
    return None
