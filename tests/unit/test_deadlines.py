"""vehicles.protocols.deadlines: a wait with a deadline that never loses the caller's cancel (cpython#86296)."""

from __future__ import annotations

import asyncio

import pytest

from vehicles.protocols import deadlines

pytestmark = pytest.mark.unit


def test_a_cancel_arriving_with_the_result_is_not_lost():
    """The inner future is already done when the caller's cancel lands: the caller is cancelled."""

    async def waiter(fut: asyncio.Future) -> str:
        asyncio.current_task().cancel()  # the cancel is pending as the wait begins
        await deadlines.wait_for(fut, 10.0)
        return "went on"  # what 3.11's asyncio.wait_for does (it returns the result)

    async def main() -> str:
        fut = asyncio.get_running_loop().create_future()
        fut.set_result("answer")
        task = asyncio.create_task(waiter(fut))
        try:
            return await task
        except asyncio.CancelledError:
            return "cancelled"

    assert asyncio.run(main()) == "cancelled"


def test_result_timeout_and_shield_as_asyncio_wait_for():
    async def main() -> tuple[str, bool, bool, bool]:
        loop = asyncio.get_running_loop()
        done = loop.create_future()
        loop.call_later(0.01, done.set_result, "ok")
        got = await deadlines.wait_for(done, 10.0)
        never = loop.create_future()
        with pytest.raises(TimeoutError):
            await deadlines.wait_for(never, 0.01)
        kept = loop.create_future()
        with pytest.raises(TimeoutError):
            await deadlines.wait_for(asyncio.shield(kept), 0.01)
        return (
            got,
            never.cancelled(),
            kept.cancelled(),
            await deadlines.wait_for(asyncio.sleep(0, True), None),
        )

    assert asyncio.run(main()) == (
        "ok",
        True,
        False,
        True,
    )  # the timed-out future is cancelled, a shielded one not


def test_keeping_cancels_reraises_a_swallowed_cancel_and_only_that():
    async def swallowing() -> str:
        try:
            with deadlines.keeping_cancels():
                asyncio.current_task().cancel()
                try:
                    await asyncio.sleep(1)  # not a wait: the await that the cancel interrupts
                except asyncio.CancelledError:
                    pass  # a library that ate it
        except asyncio.CancelledError:
            return "re-raised"
        return "lost"

    async def after_a_taskgroup() -> str:
        async def fails() -> None:
            raise ValueError

        with pytest.raises(ExceptionGroup):
            async with asyncio.TaskGroup() as tg:  # 3.11: leaves the parent's cancelling() raised
                tg.create_task(fails())
                await asyncio.sleep(1)  # not a wait: the TaskGroup's failing child cancels it
        with deadlines.keeping_cancels():
            await asyncio.sleep(0)  # one turn of the loop inside the guard, nothing awaited
        return "nothing pending"

    assert asyncio.run(swallowing()) == "re-raised"
    assert asyncio.run(after_a_taskgroup()) == "nothing pending"
