"""Request/response over MAVLink: every command goes through here.

The rules (skybrush's ``send_command_long``, MAVLink's command protocol):

* the waiter is registered *before* the command is sent, so an answer that comes back faster than
  the sender's next line is never missed;
* a command that goes unanswered is re-sent with ``confirmation`` counting up (0, 1, 2, ...), as the
  protocol asks, so the vehicle can tell a retry from a new command;
* on a lossy link a command is re-sent every ``resend_s`` *within* its budget (``timeout_s`` x
  ``retries + 1``), not once per ``timeout_s``: at 20 % loss each way an attempt fails 36 % of the
  time, so 4 attempts leave 1.7 % of commands unanswered -- one of the ~40 commands of a mission
  start every other time -- while 16 re-sends in the same 4 s leave 1e-7.  A late answer to an
  earlier send is as good as any (it is matched by command, not by send);
* MAV_RESULT_IN_PROGRESS keeps the waiter alive for the final answer;
* the outcome is a value or one of a few typed errors -- timeout, denied, unsupported, failed --
  so a caller can react to each (a denied arm is not a lost link);
* no NaN leaves here unless the vehicle's flavour documents NaN as "unchanged" for that parameter
  (``nan_ok``, from the adapter's flavour table): ArduCopter 4.0 aborts on a NaN in param 5 or 6 of
  *any* COMMAND_LONG (it converts them to integers to log the command), and a flight board would fly it.
  A non-finite parameter is refused before sending (:class:`UnsafeParameter`), which is a bug of ours,
  never of the vehicle.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vehicles.mavlink.link import MavLink
from vehicles.protocols import deadlines

log = logging.getLogger("gcs.commands")

Matcher = Callable[[Any], bool]

# MAV_RESULT values (common.xml); spelt out so this module does not depend on a dialect's names.
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED, IN_PROGRESS, CANCELLED = 0, 1, 2, 3, 4, 5, 6
RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520  # what ArduPilot before 4.0 answers instead of 512
AUTOPILOT_VERSION_ID = 148
NO_NAN: frozenset[tuple[int, int]] = frozenset()  # (command, param 1..7) pairs where NaN may be sent: none


class CommandError(Exception):
    """A command that did not succeed; ``sysid``, ``command`` and ``result`` say which and why."""

    def __init__(self, sysid: int, command: int, result: int | None, detail: str = "") -> None:
        self.sysid, self.command, self.result = sysid, command, result
        what = RESULT_NAMES.get(result, str(result)) if result is not None else "no answer"
        super().__init__(f"sysid {sysid}: command {command}: {what}{': ' + detail if detail else ''}")


class CommandTimeout(CommandError):
    """No COMMAND_ACK (or expected reply) after every retry."""


class CommandDenied(CommandError):
    """DENIED or TEMPORARILY_REJECTED after every retry: the vehicle understood and refused."""


class CommandUnsupported(CommandError):
    """UNSUPPORTED: the vehicle does not implement the command."""


class CommandFailed(CommandError):
    """FAILED or CANCELLED."""


class UnsafeParameter(CommandError):
    """A parameter that is NaN or infinite where the vehicle would not read it as "unchanged": never sent."""


def check_params(
    sysid: int, command: int, params: tuple[float, ...], allowed: frozenset[tuple[int, int]]
) -> None:
    """Raise :class:`UnsafeParameter` for a non-finite parameter the vehicle's flavour does not document."""
    for i, value in enumerate(params, start=1):
        if not math.isfinite(value) and not (math.isnan(value) and (command, i) in allowed):
            raise UnsafeParameter(
                sysid,
                command,
                None,
                f"param {i} = {value} would reach the vehicle's arithmetic "
                "(its flavour documents no NaN there); not sent",
            )


def send_schedule(timeout_s: float, retries: int, resend_s: float | None) -> tuple[float, int]:
    """(wait per send, number of sends) of one command: ``retries + 1`` sends of ``timeout_s`` each,
    or, with ``resend_s``, as many sends ``resend_s`` apart as fit the same budget (never fewer)."""
    if resend_s is None or resend_s >= timeout_s:
        return timeout_s, retries + 1
    budget = timeout_s * (retries + 1)
    return resend_s, max(retries + 1, math.floor(budget / resend_s + 1e-9))


@dataclass
class _Waiter:
    sysid: int
    mtype: str
    match: Matcher
    future: asyncio.Future


class Requester:
    """Matches replies to requests; register :meth:`feed` as a link handler."""

    def __init__(
        self, link: MavLink, timeout_s: float = 1.0, retries: int = 3, resend_s: float | None = None
    ) -> None:
        self.link = link
        self.timeout_s, self.retries = timeout_s, retries
        self.resend_s = resend_s  # None: one send per timeout_s (the plain protocol)
        # by (sysid, message type): at 200 vehicles' start-up hundreds wait at once, and every message
        # scanned them all
        self._waiters: dict[tuple[int, str], list[_Waiter]] = {}
        self.sent = 0
        self.retried = 0
        link.add_handler(self.feed)

    # --------------------------------------------------------------- waiting
    def feed(self, msg: Any) -> None:
        if not self._waiters:
            return
        waiting = self._waiters.get((msg.get_srcSystem(), msg.get_type()))
        if not waiting:
            return
        for w in list(waiting):
            if not w.future.done() and w.match(msg):
                w.future.set_result(msg)

    def expect(self, sysid: int, mtype: str, match: Matcher = lambda m: True) -> asyncio.Future:
        """A future for the next ``mtype`` from ``sysid`` that satisfies ``match``; register first, then send."""
        fut = asyncio.get_running_loop().create_future()
        w = _Waiter(sysid, mtype, match, fut)
        key = (sysid, mtype)
        self._waiters.setdefault(key, []).append(w)
        fut.add_done_callback(lambda _f: self._forget(key, w))
        return fut

    def _forget(self, key: tuple[int, str], w: _Waiter) -> None:
        waiting = self._waiters.get(key)
        if waiting is not None and w in waiting:
            waiting.remove(w)
            if not waiting:
                del self._waiters[key]

    async def wait_for(
        self, sysid: int, mtype: str, match: Matcher = lambda m: True, timeout: float | None = None
    ) -> Any:
        fut = self.expect(sysid, mtype, match)
        try:
            return await deadlines.wait_for(fut, timeout)
        finally:
            fut.cancel()

    # -------------------------------------------------------------- commands
    async def command_long(
        self,
        sysid: int,
        command: int,
        params: tuple[float, ...] = (),
        compid: int = 1,
        timeout: float | None = None,
        retries: int | None = None,
        nan_ok: frozenset[tuple[int, int]] = NO_NAN,
    ) -> Any:
        """COMMAND_LONG with retries; returns the accepting COMMAND_ACK or raises a :class:`CommandError`."""
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        check_params(sysid, command, p, nan_ok)
        d = self.link.dialect

        def build(confirmation: int) -> Any:
            return d.MAVLink_command_long_message(sysid, compid, command, confirmation, *p)

        return await self._command(sysid, command, build, timeout, retries)

    async def command_int(
        self,
        sysid: int,
        command: int,
        frame: int,
        params: tuple[float, float, float, float] = (0, 0, 0, 0),
        x: int = 0,
        y: int = 0,
        z: float = 0.0,
        compid: int = 1,
        timeout: float | None = None,
        retries: int | None = None,
        nan_ok: frozenset[tuple[int, int]] = NO_NAN,
    ) -> Any:
        """COMMAND_INT (positions as integers, no float precision loss); no confirmation field, so
        retries are plain re-sends."""
        check_params(sysid, command, (*map(float, params), 0.0, 0.0, float(z)), nan_ok)
        d = self.link.dialect

        def build(_confirmation: int) -> Any:
            return d.MAVLink_command_int_message(sysid, compid, frame, command, 0, 0, *params, x, y, z)

        return await self._command(sysid, command, build, timeout, retries)

    async def acknowledged(
        self,
        sysid: int,
        message: Any,
        ack_command: int,
        timeout: float | None = None,
        retries: int | None = None,
    ) -> Any:
        """Send a message that the vehicle answers with a COMMAND_ACK for ``ack_command`` (ArduPilot's SET_MODE:
        command = 11, its message id), with the command's retries and typed errors."""
        return await self._command(sysid, ack_command, lambda _confirmation: message, timeout, retries)

    async def _command(
        self,
        sysid: int,
        command: int,
        build: Callable[[int], Any],
        timeout: float | None,
        retries: int | None,
    ) -> Any:
        timeout = self.timeout_s if timeout is None else timeout
        retries = self.retries if retries is None else retries
        interval, sends = send_schedule(timeout, retries, self.resend_s)
        last: int | None = None
        for attempt in range(sends):
            # Both waiters exist before the send: the first answer, and the final one should the
            # first be IN_PROGRESS (several ACKs may arrive in one burst).
            fut = self.expect(sysid, "COMMAND_ACK", lambda m: m.command == command)
            final = self.expect(
                sysid, "COMMAND_ACK", lambda m: m.command == command and m.result != IN_PROGRESS
            )
            try:
                if not self.link.send(sysid, build(min(attempt, 255))):
                    raise CommandTimeout(sysid, command, None, "vehicle never heard, no address")
                self.sent += 1
                if attempt:
                    self.retried += 1
                ack = await deadlines.wait_for(fut, interval)
                if ack.result == IN_PROGRESS:
                    ack = await deadlines.wait_for(final, 10 * timeout)
            except TimeoutError:
                log.debug("sysid %d: command %d attempt %d timed out", sysid, command, attempt)
                continue
            finally:
                fut.cancel()
                final.cancel()
            last = ack.result
            if ack.result == ACCEPTED:
                return ack
            if ack.result == UNSUPPORTED:
                raise CommandUnsupported(sysid, command, ack.result)
            if ack.result in (FAILED, CANCELLED):
                raise CommandFailed(sysid, command, ack.result)
            if ack.result == DENIED:
                raise CommandDenied(sysid, command, ack.result)
            # TEMPORARILY_REJECTED: worth another try after a pause.
            await asyncio.sleep(interval / 2)
        if last == TEMPORARILY_REJECTED:
            raise CommandDenied(sysid, command, last, f"still rejected after {sends} attempts")
        raise CommandTimeout(sysid, command, None, f"{sends} attempts of {interval:.2f} s")

    async def request_message(
        self, sysid: int, message_id: int, mtype: str, param2: float = 0.0, timeout: float | None = None
    ) -> Any:
        """MAV_CMD_REQUEST_MESSAGE and the message itself (waiter registered before the command).

        The message can be lost after its request was acknowledged: the request is repeated (up to
        ``retries + 1`` times) until the message comes; one waiter catches it from any of them."""
        fut = self.expect(sysid, mtype)
        wait = self.timeout_s if timeout is None else timeout
        try:
            for attempt in range(self.retries + 1):
                await self.command_long(sysid, MAV_CMD_REQUEST_MESSAGE, (message_id, param2), timeout=timeout)
                try:
                    return await deadlines.wait_for(asyncio.shield(fut), wait)
                except TimeoutError:
                    log.debug("sysid %d: %s not received after request %d", sysid, mtype, attempt)
            raise CommandTimeout(
                sysid, MAV_CMD_REQUEST_MESSAGE, ACCEPTED, f"{mtype} never came ({self.retries + 1} requests)"
            )
        finally:
            fut.cancel()

    async def autopilot_version(self, sysid: int, timeout: float | None = None) -> Any:
        """AUTOPILOT_VERSION: by REQUEST_MESSAGE, or where that is unsupported (ArduPilot before 4.0) by
        MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (param 1 = 1), which every ArduPilot answers."""
        try:
            return await self.request_message(
                sysid, AUTOPILOT_VERSION_ID, "AUTOPILOT_VERSION", timeout=timeout
            )
        except CommandUnsupported:
            fut = self.expect(sysid, "AUTOPILOT_VERSION")
            try:
                await self.command_long(sysid, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,), timeout=timeout)
                return await deadlines.wait_for(
                    asyncio.shield(fut), self.timeout_s if timeout is None else timeout
                )
            except TimeoutError:
                raise CommandTimeout(
                    sysid, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, ACCEPTED, "AUTOPILOT_VERSION never came"
                ) from None
            finally:
                fut.cancel()
