"""MQTT bridge: publishes the mission's state, takes operator commands, never stalls the mission.

The mission calls :meth:`MqttBridge.publish`, which only appends to a bounded buffer and returns at
once: a broker that is down, slow or restarting can cost messages (the oldest are dropped first,
and counted) but never flight control.  :meth:`MqttBridge.run` is the bridge's own task: it
connects with exponential backoff, re-publishes the latest retained messages after every
(re)connection (a restarted broker may have forgotten them), drains the buffer, and answers
commands on ``P/cmd/<verb>`` with a :class:`CommandResult` on ``P/cmd/<verb>/result``.
A message whose publication fails stays at the head of the buffer and goes out after reconnecting.

With ``mqtts://`` the connection is TLS (the broker's certificate and name verified against the
configured CA), with a username and password and optionally a client certificate; who may publish
or read which topic is the broker's ACL (``config/mosquitto/``).  A broker that refuses us (bad
password, not authorised) is retried with the same backoff as one that is down, and the reason is
kept in :attr:`BridgeStats.last_error`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import secrets
import ssl
import time
from collections import deque
from dataclasses import dataclass, field

import aiomqtt
from pydantic import BaseModel

from gcs.bridges.addresses import parse_mqtt_url
from gcs.bridges.messages import Status
from gcs.bridges.operator_commands import CommandHandler, CommandRefused, execute
from vehicles.protocols.deadlines import keeping_cancels

log = logging.getLogger("gcs.mqtt")
client_log = logging.getLogger("gcs.mqtt.client")  # aiomqtt's and paho's lines, rate-limited like ours

MAX_VERB = 64  # longer topic levels under P/cmd/ are dropped unanswered
INCOMING_LIMIT = 1000  # commands waiting for the handler; a flood beyond this is discarded by aiomqtt


__all__ = ["BridgeStats", "CommandHandler", "CommandRefused", "MqttBridge", "parse_mqtt_url"]


@dataclass
class BridgeStats:
    published: int = 0
    dropped: int = 0
    connects: int = 0
    commands: int = 0
    command_errors: int = 0
    connected: bool = False
    last_error: str = ""


@dataclass(frozen=True)
class _Outgoing:
    topic: str
    payload: bytes
    qos: int
    retain: bool


@dataclass
class MqttBridge:
    host: str
    port: int
    prefix: str = "gcs"
    handler: CommandHandler | None = None
    buffer: int = 1000
    identifier: str | None = None
    backoff_initial: float = 0.2
    backoff_max: float = 5.0
    publish_timeout: float = 5.0
    timeout: float = 5.0  # one broker operation (connect, subscribe); past it the connection is retried
    username: str | None = None
    password: str | None = field(default=None, repr=False)  # never in a repr, a log or a traceback
    tls: ssl.SSLContext | None = None  # mqtts://: verifies the broker, may carry our client certificate
    stats: BridgeStats = field(default_factory=BridgeStats)

    def __post_init__(self) -> None:
        if self.identifier is None:  # never the empty id: some brokers (amqtt) share one session between them
            self.identifier = f"gcs-{self.prefix.replace('/', '-')}-{os.getpid()}-{secrets.token_hex(3)}"
        self._outbox: deque[_Outgoing] = deque()
        self._retained: dict[str, _Outgoing] = {}
        self._wake = asyncio.Event()

    # ------------------------------------------------------------------ the mission's side
    def topic(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    def publish(self, suffix: str, message: BaseModel, *, qos: int = 0, retain: bool = False) -> None:
        """Queue ``message`` for ``P/suffix``; never blocks, never raises for broker trouble."""
        item = _Outgoing(self.topic(suffix), message.model_dump_json().encode(), qos, retain)
        if retain:
            self._retained[item.topic] = item
        if len(self._outbox) >= self.buffer:
            self._outbox.popleft()
            self.stats.dropped += 1
        self._outbox.append(item)
        self._wake.set()

    @property
    def pending(self) -> int:
        """Messages waiting for the broker."""
        return len(self._outbox)

    async def flush(self, timeout: float) -> bool:
        """Wait until the buffer is empty (True) or ``timeout`` passes (False)."""
        deadline = time.monotonic() + timeout
        while self._outbox and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        return not self._outbox

    # ------------------------------------------------------------------ the bridge's task
    async def run(self) -> None:
        """Connect, publish, answer commands; reconnect with backoff; until cancelled."""
        backoff = self.backoff_initial
        will = aiomqtt.Will(
            self.topic("status"),
            Status(time=time.time(), state="offline").model_dump_json(),
            qos=1,
            retain=True,
        )
        while True:
            try:
                async with contextlib.AsyncExitStack() as stack:
                    # aiomqtt waits with asyncio.wait_for, which on 3.11 may turn our cancel into its result or
                    # error (the CONNACK's refusal): the reconnect loop would then never end
                    with keeping_cancels():
                        client = await stack.enter_async_context(
                            aiomqtt.Client(
                                self.host,
                                self.port,
                                identifier=self.identifier,
                                will=will,
                                keepalive=10,
                                timeout=self.timeout,
                                username=self.username,
                                password=self.password,
                                tls_context=self.tls,
                                max_queued_incoming_messages=INCOMING_LIMIT,
                                logger=client_log,
                            )
                        )
                        self.stats.connected = True
                        self.stats.connects += 1
                        backoff = self.backoff_initial
                        log.info(
                            "MQTT connected to %s:%d%s%s",
                            self.host,
                            self.port,
                            " (TLS)" if self.tls else "",
                            f" as {self.username!r}" if self.username else "",
                        )
                        await client.subscribe(self.topic("cmd/+"), qos=1)
                    self._requeue_retained()
                    async with asyncio.TaskGroup() as tasks:
                        tasks.create_task(self._drain(client))
                        tasks.create_task(self._receive(client))
            except* aiomqtt.MqttError as group:
                self.stats.connected = False
                self.stats.last_error = str(group.exceptions[0])
                hint = (
                    " -- check mqtt_username, the password and the broker's ACL"
                    if "authori" in self.stats.last_error.lower()
                    or "password" in self.stats.last_error.lower()
                    else ""
                )
                log.warning(
                    "MQTT %s:%d unavailable (%s%s); retrying in %.1f s",
                    self.host,
                    self.port,
                    self.stats.last_error,
                    hint,
                    backoff,
                )
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2.0, self.backoff_max)

    def _requeue_retained(self) -> None:
        queued = {item.topic for item in self._outbox if item.retain}
        for topic, item in self._retained.items():
            if topic not in queued:
                self._outbox.appendleft(item)
        self._wake.set()

    async def _drain(self, client: aiomqtt.Client) -> None:
        while True:
            if not self._outbox:
                self._wake.clear()
                await self._wake.wait()
                continue
            item = self._outbox[0]
            with keeping_cancels():  # a swallowed cancel here would keep the TaskGroup (and shutdown) waiting
                await client.publish(
                    item.topic, item.payload, qos=item.qos, retain=item.retain, timeout=self.publish_timeout
                )
            if self._outbox and self._outbox[0] is item:
                self._outbox.popleft()
            self.stats.published += 1

    async def _receive(self, client: aiomqtt.Client) -> None:
        commands = self.topic("cmd/+")
        async for message in client.messages:
            # Only what we subscribed to is a command: a broker may deliver more (amqtt 0.12 sends a new
            # connection the retained messages of every filter any client has subscribed to).
            if message.topic.matches(commands):
                await self._handle(str(message.topic), message.payload)

    async def _handle(self, topic: str, payload: object) -> None:
        verb = topic.removeprefix(self.topic("cmd/"))
        self.stats.commands += 1
        if len(verb) > MAX_VERB:  # an answer on P/cmd/<64 KiB of junk>/result would only feed the flood
            self.stats.command_errors += 1
            log.warning("MQTT command on a topic level of %d characters dropped", len(verb))
            return
        result = await execute(verb, payload, self.handler, source="MQTT")
        if not result.ok:
            self.stats.command_errors += 1
        self.publish(f"cmd/{verb}/result", result, qos=1)
