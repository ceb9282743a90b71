"""Waits on conditions, never on the clock: poll until a condition holds, or fail saying what was awaited.

Why one helper: a fixed sleep is either too short on a busy machine (the test fails at random) or too
long everywhere (the suite is slow).  A condition with a generous deadline is both fast and safe, and
its failure message names what never happened.

The only other waits a test may use are named here too, so that every ``sleep`` in the suite is
obviously one of three kinds: a poll inside these helpers, a *quiet window* (:func:`observe_quiet_for`,
the one tool for "nothing happens"), or the pacing of a fake peer's or fake mission's own send loop
(commented ``pacing`` where it stands: nothing waits on it, it only keeps a sender from flooding).
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import time
from collections.abc import Awaitable, Callable, Iterator
from typing import TypeVar

T = TypeVar("T")
DEADLINE_S = 30.0  # generous: 10x and more the stalls of a loaded 2-core machine


class Deadline:
    """A point in time after which a wait has failed; :meth:`check` raises naming what was awaited.

    Shared by the blocking and the asyncio waits so that both fail with the same words.
    """

    def __init__(self, timeout: float, what: str) -> None:
        self.timeout, self.what = timeout, what
        self.end = time.monotonic() + timeout

    def check(self, detail: str = "") -> None:
        """Raise AssertionError once the deadline has passed (``detail`` adds what was seen last)."""
        if time.monotonic() > self.end:
            extra = f" ({detail})" if detail else ""
            raise AssertionError(f"timed out after {self.timeout:.0f} s waiting for {self.what}{extra}")


def wait_until(
    cond: Callable[[], T],
    what: str,
    timeout: float = DEADLINE_S,
    poll: float = 0.02,
    detail: Callable[[], str] | None = None,
) -> T:
    """Block until ``cond()`` is truthy and return it; AssertionError naming ``what`` after ``timeout`` s.

    ``detail``, if given, is asked on failure for what was seen instead (e.g. a server's counters).
    """
    deadline = Deadline(timeout, what)
    while not (value := cond()):
        deadline.check(detail() if detail else "")
        time.sleep(poll)
    return value


async def until(
    cond: Callable[[], T | Awaitable[T]],
    what: str,
    timeout: float = DEADLINE_S,
    poll: float = 0.01,
    detail: Callable[[], str] | None = None,
) -> T:
    """The asyncio form of :func:`wait_until` (yields to the loop between polls).

    ``cond`` may be a coroutine function (e.g. a question to a browser or an SDK): its result is awaited.
    """
    deadline = Deadline(timeout, what)
    while True:
        value = cond()
        if inspect.isawaitable(value):
            value = await value
        if value:
            return value
        deadline.check(detail() if detail else "")
        await asyncio.sleep(poll)


def _quiet_window(seconds: float, what: str, cond: Callable[[], bool] | None, poll: float) -> Iterator[float]:
    """The steps of a quiet window: yields how long to sleep next; raises if ``cond()`` turns true."""
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        if cond is not None and cond():
            raise AssertionError(f"{what} within the {seconds:g} s quiet window")
        yield min(poll, left)


def observe_quiet_for(seconds: float, what: str, cond: Callable[[], bool] | None = None) -> None:
    """Watch for ``seconds`` that ``what`` does *not* happen; AssertionError naming it if ``cond()`` turns true.

    Why a fixed window is the right tool here, and only here: "nothing happens" has no event to wait
    for, so the observation needs a length.  A busy machine only makes the window *weaker* (fewer
    chances to see a stray event), never makes a correct program fail, so this cannot be flaky;
    choose ``seconds`` longer than the period of the thing that must not happen.  Without ``cond``
    the caller asserts after the window (e.g. "still exactly one request").
    """
    for step in _quiet_window(seconds, what, cond, 0.02):
        time.sleep(step)


async def quiet_for(seconds: float, what: str, cond: Callable[[], bool] | None = None) -> None:
    """The asyncio form of :func:`observe_quiet_for` (the loop keeps running during the window)."""
    for step in _quiet_window(seconds, what, cond, 0.01):
        await asyncio.sleep(step)


async def cancelled(*tasks: asyncio.Task) -> None:
    """Cancel ``tasks`` and wait until each has ended, so that none outlives the test that started it."""
    for task in tasks:
        task.cancel()
    for task in tasks:
        with contextlib.suppress(asyncio.CancelledError):
            await task
