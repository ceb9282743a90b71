"""An asyncio UDP proxy that impairs each direction as its :class:`DirectionModel` decides.

Clients (vehicles) send to the ``listen`` address; every client address gets its own upstream
socket towards ``to`` (the GCS), as a NAT would, so the server still sees one source address per
client and its replies find their way back to the right one.  "Up" is client -> server, "down"
server -> client.  Datagrams are carried as bytes; nothing is parsed, so a torn or malformed
datagram is impaired like any other.

Delivery waits in a heap per direction and one loop timer (``call_at``) per direction sends
whatever is due, at the times the model chose (a timer per datagram costs too much at 1000/s); the model's
clock is the loop's, counted from :meth:`UdpProxy.start`.  The number of client flows is bounded
(oldest forgotten first) so a spray of source ports cannot grow memory.
"""

from __future__ import annotations

import asyncio
import heapq
import logging
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sim_vehicles.netem.model import DOWN, UP, DirectionModel
from vehicles.mavlink.hostport import Address

log = logging.getLogger("netem.proxy")

MAX_FLOWS = 256


class _Listen(asyncio.DatagramProtocol):
    def __init__(self, proxy: UdpProxy) -> None:
        self.proxy = proxy

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.proxy._from_client(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        log.debug("listen socket: %s", exc)


class _Upstream(asyncio.DatagramProtocol):
    def __init__(self, proxy: UdpProxy, client: Address) -> None:
        self.proxy, self.client = proxy, client

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.proxy._from_server(data, self.client)

    def error_received(self, exc: Exception) -> None:
        log.debug(
            "upstream of %s: %s", self.client, exc
        )  # server not (yet) listening: like a radio, say nothing


@dataclass
class Flow:
    """One client and its upstream socket (``None`` until it is open; datagrams wait in ``pending``)."""

    client: Address
    transport: asyncio.DatagramTransport | None = None
    pending: list[bytes] = field(default_factory=list)


class UdpProxy:
    def __init__(
        self,
        listen: Address,
        to: Address,
        up: DirectionModel,
        down: DirectionModel,
        on_event: Callable[[str], None] | None = None,
    ) -> None:
        self.listen, self.to = listen, to
        self.models = {UP: up, DOWN: down}
        self.on_event = on_event or (lambda line: None)
        self.flows: OrderedDict[Address, Flow] = OrderedDict()
        self._transport: asyncio.DatagramTransport | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._t0 = 0.0
        # departures waiting, per direction: (time, order, deliver, datagram); one timer per direction
        self._queues: dict[str, list[tuple[float, int, Callable[[bytes], None], bytes]]] = {UP: [], DOWN: []}
        self._timer: dict[str, asyncio.TimerHandle] = {}
        self._pushed = 0
        self._connecting: set[asyncio.Task] = set()

    # ------------------------------------------------------------ lifecycle
    async def start(self) -> Address:
        """Bind the listen socket; the impairment clock starts now.  Returns the bound address."""
        self._loop = asyncio.get_running_loop()
        self._t0 = self._loop.time()
        transport, _ = await self._loop.create_datagram_endpoint(
            lambda: _Listen(self), local_addr=self.listen
        )
        self._transport = transport  # type: ignore[assignment]
        return self.address

    @property
    def address(self) -> Address:
        assert self._transport is not None, "proxy not started"
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    def now(self) -> float:
        """Seconds since :meth:`start` (the models' clock)."""
        assert self._loop is not None, "proxy not started"
        return self._loop.time() - self._t0

    def close(self) -> None:
        for timer in self._timer.values():
            timer.cancel()
        self._timer.clear()
        for queue in self._queues.values():
            queue.clear()
        for task in self._connecting:
            task.cancel()
        for flow in self.flows.values():
            if flow.transport is not None:
                flow.transport.close()
        self.flows.clear()
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def start_outage(self, duration_s: float) -> None:
        """A total outage of both directions from now on, for ``duration_s``."""
        now = self.now()
        for model in self.models.values():
            model.start_outage(now, duration_s)
        self.on_event(f"proxy: outage at {now:.3f} s for {duration_s:g} s (both directions)")

    # -------------------------------------------------------------- forward
    def _from_client(self, data: bytes, client: Address) -> None:
        flow = self.flows.get(client)
        if flow is None:
            flow = self._open_flow(client)
        else:
            self.flows.move_to_end(client)
        self._impair(UP, data, lambda d, f=flow: self._send_up(f, d))

    def _from_server(self, data: bytes, client: Address) -> None:
        self._impair(DOWN, data, lambda d, c=client: self._send_down(c, d))

    def _impair(self, direction: str, data: bytes, deliver: Callable[[bytes], None]) -> None:
        decision = self.models[direction].decide(self.now())
        queue = self._queues[direction]
        for t in decision.departures:
            self._pushed += 1
            heapq.heappush(queue, (t, self._pushed, deliver, data))
        if decision.departures:
            self._wake(direction)

    def _wake(self, direction: str) -> None:
        """Keep one timer per direction, set for the earliest departure waiting."""
        assert self._loop is not None
        queue = self._queues[direction]
        if not queue:
            return
        first = queue[0][0]
        timer = self._timer.get(direction)
        if timer is not None and not timer.cancelled() and timer.when() <= self._t0 + first:
            return
        if timer is not None:
            timer.cancel()
        self._timer[direction] = self._loop.call_at(self._t0 + first, self._drain, direction)

    def _drain(self, direction: str) -> None:
        """Send everything due (one timer wake-up serves a burst of datagrams)."""
        self._timer.pop(direction, None)
        queue = self._queues[direction]
        now = self.now()
        while queue and queue[0][0] <= now:
            _, _, deliver, data = heapq.heappop(queue)
            deliver(data)
        self._wake(direction)

    def _send_up(self, flow: Flow, data: bytes) -> None:
        if flow.transport is not None:
            flow.transport.sendto(data)
        elif flow.client in self.flows:
            flow.pending.append(data)

    def _send_down(self, client: Address, data: bytes) -> None:
        if self._transport is not None:
            self._transport.sendto(data, client)

    def _open_flow(self, client: Address) -> Flow:
        assert self._loop is not None
        flow = self.flows[client] = Flow(client)
        while len(self.flows) > MAX_FLOWS:
            _, old = self.flows.popitem(last=False)
            if old.transport is not None:
                old.transport.close()

        async def connect() -> None:
            try:
                transport, _ = await self._loop.create_datagram_endpoint(  # type: ignore[union-attr]
                    lambda: _Upstream(self, client), remote_addr=self.to
                )
            except OSError as exc:
                log.warning("cannot open an upstream socket for %s:%d: %s", *client, exc)
                self.flows.pop(client, None)
                return
            if self.flows.get(client) is not flow:  # forgotten meanwhile
                transport.close()
                return
            flow.transport = transport  # type: ignore[assignment]
            for d in flow.pending:
                transport.sendto(d)
            flow.pending.clear()
            log.info("client %s:%d -> upstream %s:%d", *client, *transport.get_extra_info("sockname")[:2])

        task = self._loop.create_task(connect())
        self._connecting.add(task)
        task.add_done_callback(self._connecting.discard)
        return flow
