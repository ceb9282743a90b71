"""An MQTT client for synchronous end-to-end tests: records every message, sends commands.

The end-to-end tests drive real processes with blocking calls; the probe runs aiomqtt on its own
event loop in a thread, so a test can subscribe, read what arrived so far, wait (bounded) for a
message that satisfies a condition, and publish a command and wait for its answer.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Self

import aiomqtt
from pydantic import BaseModel
from waiting import wait_until

from gcs.bridges.messages import CommandResult


@dataclass(frozen=True)
class Received:
    at: float  # monotonic
    topic: str
    payload: bytes
    retain: bool


class Probe:
    def __init__(self, port: int, prefix: str, host: str = "127.0.0.1") -> None:
        self.port, self.prefix, self.host = port, prefix, host
        self.messages: list[Received] = []
        self._lock = threading.Lock()
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._client: aiomqtt.Client | None = None
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        if not self._ready.wait(10):
            raise AssertionError(f"probe could not connect to 127.0.0.1:{port}: {self._error}")

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        try:
            self._loop.run_until_complete(self._main())
        except BaseException as exc:  # noqa: BLE001 - reported to the test through _error / wait_for
            self._error = exc
        finally:
            self._loop.close()

    async def _main(self) -> None:
        self._stop = asyncio.Event()
        topic = f"{self.prefix}/#"
        async with aiomqtt.Client(
            self.host, self.port, identifier=f"probe-{uuid.uuid4().hex[:10]}"
        ) as client:
            self._client = client
            await client.subscribe(topic, qos=1)
            self._ready.set()
            reader = asyncio.create_task(self._read(client, topic))
            stop = asyncio.create_task(self._stop.wait())
            await asyncio.wait(
                [reader, stop], return_when=asyncio.FIRST_COMPLETED
            )  # closed, or the broker went
            for task in (reader, stop):
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
            if reader.done() and not reader.cancelled() and reader.exception() is not None:
                raise reader.exception()

    async def _read(self, client: aiomqtt.Client, topic: str) -> None:
        async for m in client.messages:
            if m.topic.matches(topic):
                with self._lock:
                    self.messages.append(Received(time.monotonic(), str(m.topic), bytes(m.payload), m.retain))

    def close(self) -> None:
        if self._stop is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ reading
    def received(self, suffix: str, since: int = 0) -> list[Received]:
        """Messages on ``P/suffix`` (``+`` matches one level) from index ``since`` on."""
        want = aiomqtt.Topic(f"{self.prefix}/{suffix}") if "+" not in suffix else None
        with self._lock:
            msgs = self.messages[since:]
        if want is not None:
            return [m for m in msgs if m.topic == str(want)]
        return [m for m in msgs if aiomqtt.Topic(m.topic).matches(f"{self.prefix}/{suffix}")]

    def models(self, suffix: str, model: type[BaseModel], since: int = 0) -> list:
        return [model.model_validate_json(m.payload) for m in self.received(suffix, since)]

    def mark(self) -> int:
        with self._lock:
            return len(self.messages)

    def wait_for(
        self,
        suffix: str,
        model: type[BaseModel],
        cond: Callable[[object], bool] = lambda m: True,
        timeout: float = 30.0,
        since: int = 0,
        what: str = "",
    ):
        """The first message on ``P/suffix`` from ``since`` on whose model satisfies ``cond``."""
        seen = since

        def first_match():
            nonlocal seen
            upto = self.mark()  # taken first: a message arriving meanwhile is read again, never skipped
            for m in self.received(suffix, seen):
                obj = model.model_validate_json(m.payload)
                if cond(obj):
                    return obj
            seen = upto
            if not self._thread.is_alive():
                raise AssertionError(f"probe disconnected: {self._error!r}")
            return None

        return wait_until(first_match, f"a {suffix} message {what}".rstrip(), timeout, poll=0.05)

    # ------------------------------------------------------------------ commands
    def publish(self, suffix: str, payload: str | bytes) -> None:
        assert self._client is not None
        future = asyncio.run_coroutine_threadsafe(
            self._client.publish(f"{self.prefix}/{suffix}", payload, qos=1), self._loop
        )
        future.result(10)

    def command(self, verb: str, payload: str | bytes = "", timeout: float = 10.0) -> CommandResult:
        """Publish on ``P/cmd/<verb>`` and return the first answer on ``P/cmd/<verb>/result`` after it."""
        since = self.mark()
        self.publish(f"cmd/{verb}", payload)
        return self.wait_for(
            f"cmd/{verb}/result",
            CommandResult,
            timeout=timeout,
            since=since,
            what=f"answering {verb} {payload!r}",
        )
