"""Waits with a deadline that never lose a cancellation (Python 3.11's ``asyncio.wait_for`` can).

Why: on Python 3.11, ``asyncio.wait_for`` returns the inner result -- or raises the inner exception --
when the task is cancelled in the same loop iteration that the inner future completes
(python/cpython#86296, fixed by the 3.12 rewrite).  The cancellation is then gone: a loop that
reconnects or polls goes on for ever, and the TaskGroup that cancelled it waits for ever -- Ctrl-C
that never ends the GCS.  The test suite met it as a hung MQTT bridge whose CONNACK refusal arrived
together with the test's cancel.

Two tools:

* :func:`wait_for` -- ``asyncio.wait_for``'s contract on ``asyncio.timeout``, whose exit asks the task
  whether a cancel is still pending, so a cancellation always wins;
* :func:`keeping_cancels` -- around a call into a library which still uses ``asyncio.wait_for`` inside
  (aiomqtt): re-raises the cancel that the call may have swallowed.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Iterator
from typing import TypeVar

T = TypeVar("T")


async def wait_for(aw: Awaitable[T], timeout: float | None) -> T:
    """Await ``aw`` for at most ``timeout`` seconds (None: no limit); TimeoutError past it.

    As ``asyncio.wait_for``: on the timeout the awaited future or coroutine is cancelled (wrap it in
    ``asyncio.shield`` to keep it); unlike it on 3.11, a cancel of the caller is never turned into a result.
    """
    async with asyncio.timeout(timeout):
        return await aw


@contextlib.contextmanager
def keeping_cancels() -> Iterator[None]:
    """Around a call into a library that may swallow a cancel: raise CancelledError after it if one came.

    ``Task.cancelling()`` counts the cancel requests not yet taken back (``uncancel``); a library that ate
    the CancelledError leaves it higher than before the call.  Counted across the call only, because 3.11's
    TaskGroup leaves its parent's count raised after a child failed: a count compared with zero would see
    a cancel that never was.
    """
    task = asyncio.current_task()
    before = task.cancelling() if task is not None else 0
    try:
        yield
    finally:
        if task is not None and task.cancelling() > before:
            raise asyncio.CancelledError(
                "a cancel that a library's asyncio.wait_for swallowed (cpython#86296)"
            )
