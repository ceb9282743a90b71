"""Waits on conditions, never on the clock: poll until a condition holds, or fail saying what was awaited.

Why one helper: a fixed sleep is either too short on a busy machine (the test fails at random) or too
long everywhere (the suite is slow).  A condition with a generous deadline is both fast and safe, and
its failure message names what never happened.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")
DEADLINE_S = 30.0  # generous: 10x and more the stalls of a loaded 2-core machine


def wait_until(cond: Callable[[], T], what: str, timeout: float = DEADLINE_S, poll: float = 0.02) -> T:
    """Block until ``cond()`` is truthy and return it; AssertionError naming ``what`` after ``timeout`` s."""
    end = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(poll)


async def until(cond: Callable[[], T], what: str, timeout: float = DEADLINE_S, poll: float = 0.01) -> T:
    """The asyncio form of :func:`wait_until` (yields to the loop between polls)."""
    end = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        await asyncio.sleep(poll)
