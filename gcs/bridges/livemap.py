"""Live map: a small web page served by the GCS, updated over server-sent events.

The page (``static/``: plain HTML, CSS and JavaScript, no CDN, so it works offline in the field)
draws the region, the quad-tree grid, each MAV's footprint coloured by depth, the tracks with their
uncertainty and recent trails, and a per-vehicle status table.  The server keeps the latest message
of every topic (a new viewer gets the whole picture at once) and pushes each new one to every open
page through a bounded queue: a slow or stalled browser loses updates, never the mission's time.

It takes the same ``publish(suffix, message, qos=, retain=)`` calls as the MQTT bridge, so the
mission feeds both through one interface, and the same commands: ``POST /api/cmd/<verb>`` with the
JSON payload of ``P/cmd/<verb>`` answers with the :class:`~gcs.bridges.messages.CommandResult`
(200 when done, 400 when malformed or refused).  Only ``Content-Type: application/json`` is taken
(a cross-origin JSON POST needs a CORS preflight, which this server never grants).

Every request first passes :class:`~gcs.bridges.access.AccessPolicy`: the Host and Origin allow-list
(DNS rebinding, other web sites in the operator's browser) and the bearer token (commands; viewing
too with ``token_view``).  Memory is bounded whoever connects: at most ``max_clients`` event
streams (the next gets 503, counted), ``queue_size`` events queued per page, a page that stops
reading for ``WRITE_TIMEOUT_S`` is closed, and a request body is at most ``BODY_LIMIT`` bytes.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import ssl
import time
from dataclasses import dataclass, field
from importlib import resources

from aiohttp import web
from pydantic import BaseModel

from gcs.bridges.access import AccessPolicy
from gcs.bridges.addresses import is_loopback
from gcs.bridges.operator_commands import CommandHandler, execute
from vehicles.protocols import deadlines

log = logging.getLogger("gcs.livemap")

ASSETS = {
    "/": ("index.html", "text/html"),
    "/app.js": ("app.js", "text/javascript"),
    "/style.css": ("style.css", "text/css"),
}


WRITE_TIMEOUT_S = 10.0  # a page that takes longer than this to take one event is dropped (its slot freed)
KEEPALIVE_S = 15.0  # a comment line on an idle stream, so proxies and browsers keep it open
GONE_POLL_S = 0.5  # how soon an idle stream notices its page has gone
BODY_LIMIT = 64 * 1024  # a command is a few dozen bytes


@dataclass
class HttpStats:
    dropped: int = 0  # events a slow page lost (its queue was full)
    unauthorized: int = 0  # 401: no or wrong token
    forbidden: int = 0  # 403: foreign Host or Origin
    streams: int = 0  # event streams open now
    streams_peak: int = 0
    streams_refused: int = 0  # 503: http_max_clients already open
    streams_stalled: int = 0  # closed because the page stopped reading


@dataclass
class LiveMap:
    host: str = "127.0.0.1"
    port: int = 8080
    queue_size: int = 256
    handler: CommandHandler | None = None
    token: str | None = field(default=None, repr=False)
    token_view: bool = False
    hosts: tuple[str, ...] = ()
    max_clients: int = 16
    tls: ssl.SSLContext | None = None  # HTTPS, so a token sent over a network is not in clear
    stats: HttpStats = field(default_factory=HttpStats)
    _latest: dict[str, str] = field(default_factory=dict)
    _clients: set[asyncio.Queue[str]] = field(default_factory=set)
    _bound_port: int | None = None
    _ready: asyncio.Event = field(default_factory=asyncio.Event)
    _runner: web.AppRunner | None = None
    _policy: AccessPolicy | None = None

    @property
    def dropped(self) -> int:
        return self.stats.dropped

    # ------------------------------------------------------------------ the mission's side
    def publish(self, suffix: str, message: BaseModel, *, qos: int = 0, retain: bool = False) -> None:
        """Remember the newest ``message`` of ``suffix`` and push it to every open page."""
        event = json.dumps({"topic": suffix, "message": json.loads(message.model_dump_json())})
        self._latest[suffix] = event
        for q in self._clients:
            if q.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
                self.stats.dropped += 1
            q.put_nowait(event)

    @property
    def url(self) -> str:
        return f"{self.scheme}://{self.host}:{self._bound_port or self.port}/"

    @property
    def scheme(self) -> str:
        return "https" if self.tls is not None else "http"

    async def ready(self) -> int:
        """Wait until the server listens; returns the bound port (useful with port 0)."""
        await self._ready.wait()
        assert self._bound_port is not None
        return self._bound_port

    # ------------------------------------------------------------------ the server's task
    async def start(self) -> int:
        """Bind and listen (raises OSError, e.g. for a port in use); returns the bound port."""
        app = web.Application(middlewares=[self._guard], client_max_size=BODY_LIMIT)
        for path in ASSETS:
            app.router.add_get(path, self._asset)
        app.router.add_get("/events", self._events)
        app.router.add_get("/api/snapshot", self._snapshot)
        app.router.add_post("/api/cmd/{verb}", self._command)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False, shutdown_timeout=0.5)
        await self._runner.setup()
        try:
            site = web.TCPSite(self._runner, self.host, self.port, ssl_context=self.tls)
            await site.start()
        except BaseException:
            await self._runner.cleanup()
            self._runner = None
            raise
        sockets = site._server.sockets if site._server else []
        self._bound_port = sockets[0].getsockname()[1] if sockets else self.port
        self._policy = AccessPolicy.for_server(
            self.host, self._bound_port, self.hosts, self.token, self.token_view, self.scheme
        )
        if self.tls is None and self.token is not None and not is_loopback(self.host):
            log.warning(
                "live map on %s over plain HTTP: the token travels in clear on the network "
                "(set http_cert_file)",
                self.url,
            )
        self._ready.set()
        log.info(
            "live map on %s (commands %s)",
            self.url,
            "need the bearer token" if self.token else "from the map page on this machine only",
        )
        return self._bound_port

    @web.middleware
    async def _guard(self, request: web.Request, handler) -> web.StreamResponse:
        """Every request passes the access policy first (Host, Origin, token: see gcs.bridges.access)."""
        assert self._policy is not None
        refusal = self._policy.check(request.method, request.path, request.headers)
        if refusal is None:
            return await handler(request)
        if refusal.status == 401:
            self.stats.unauthorized += 1
        else:
            self.stats.forbidden += 1
        log.warning(
            "HTTP %s %s from %s refused (%d): %s",
            request.method,
            request.path,
            request.remote,
            refusal.status,
            refusal.reason,
        )
        headers = {"WWW-Authenticate": 'Bearer realm="gcs"'} if refusal.status == 401 else {}
        return web.json_response(
            {"ok": False, "error": refusal.reason}, status=refusal.status, headers=headers
        )

    async def run(self) -> None:
        """Serve until cancelled (starting first if :meth:`start` was not called), then close every stream."""
        if self._runner is None:
            await self.start()
        try:
            await asyncio.Event().wait()
        finally:
            for q in list(self._clients):  # wake every stream so it ends
                if q.full():
                    q.get_nowait()
                q.put_nowait("")
            if self._runner is not None:
                await self._runner.cleanup()
                self._runner = None

    async def close(self) -> None:
        """Release the listening socket if :meth:`run` never got to (idempotent)."""
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None

    async def _asset(self, request: web.Request) -> web.Response:
        name, kind = ASSETS[request.path]
        body = resources.files("gcs.bridges").joinpath("static", name).read_bytes()
        return web.Response(body=body, content_type=kind, headers={"Cache-Control": "no-cache"})

    async def _command(self, request: web.Request) -> web.Response:
        verb = request.match_info["verb"]
        if request.content_type != "application/json":
            return web.json_response(
                {"ok": False, "error": "Content-Type must be application/json"}, status=415
            )
        result = await execute(verb, await request.read(), self.handler, source="HTTP")
        return web.json_response(json.loads(result.model_dump_json()), status=200 if result.ok else 400)

    async def _snapshot(self, request: web.Request) -> web.Response:
        return web.json_response({k: json.loads(v)["message"] for k, v in self._latest.items()})

    async def _events(self, request: web.Request) -> web.StreamResponse:
        if len(self._clients) >= self.max_clients:
            self.stats.streams_refused += 1
            log.warning(
                "HTTP event stream from %s refused: %d open (http_max_clients)",
                request.remote,
                len(self._clients),
            )
            return web.json_response(
                {"ok": False, "error": f"{len(self._clients)} viewers already (the limit)"},
                status=503,
                headers={"Retry-After": "5"},
            )
        q: asyncio.Queue[str] = asyncio.Queue(self.queue_size)
        for event in list(self._latest.values()):
            if not q.full():
                q.put_nowait(event)
        self._clients.add(q)  # before the first await: the limit holds however many arrive at once
        self.stats.streams = len(self._clients)
        self.stats.streams_peak = max(self.stats.streams_peak, self.stats.streams)
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-cache"})
        try:
            await resp.prepare(request)
            last_write = time.monotonic()
            while True:
                try:
                    event = await deadlines.wait_for(q.get(), GONE_POLL_S)
                except TimeoutError:
                    if request.transport is None or request.transport.is_closing():
                        break  # the page went away: free its slot now, not at the next write
                    if time.monotonic() - last_write >= KEEPALIVE_S:
                        await deadlines.wait_for(resp.write(b": keep-alive\n\n"), WRITE_TIMEOUT_S)
                        last_write = time.monotonic()
                    continue
                if not event:
                    break
                await deadlines.wait_for(resp.write(f"data: {event}\n\n".encode()), WRITE_TIMEOUT_S)
                last_write = time.monotonic()
        except TimeoutError:
            self.stats.streams_stalled += 1
            log.warning("HTTP event stream to %s stalled for %.0f s: closed", request.remote, WRITE_TIMEOUT_S)
        except ConnectionResetError:
            pass  # the page went away
        finally:
            self._clients.discard(q)
            self.stats.streams = len(self._clients)
        return resp
