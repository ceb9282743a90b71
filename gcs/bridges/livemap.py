"""Live map: a small web page served by the GCS, updated over server-sent events.

The page (``static/``: plain HTML, CSS and JavaScript, no CDN, so it works offline in the field)
draws the region, the quad-tree grid, each MAV's footprint coloured by depth, the tracks with their
uncertainty and recent trails, and a per-vehicle status table.  The server keeps the latest message
of every topic (a new viewer gets the whole picture at once) and pushes each new one to every open
page through a bounded queue: a slow or stalled browser loses updates, never the mission's time.

It takes the same ``publish(suffix, message, qos=, retain=)`` calls as the MQTT bridge, so the
mission feeds both through one interface, and the same commands: ``POST /api/cmd/<verb>`` with the
JSON payload of ``P/cmd/<verb>`` answers with the :class:`~gcs.bridges.messages.CommandResult`
(200 when done, 400 when malformed or refused).  Only ``Content-Type: application/json`` from the
page's own origin is taken, so another web site open in the operator's browser cannot post one
(a cross-origin JSON POST needs a CORS preflight, which this server never grants).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from dataclasses import dataclass, field
from importlib import resources

from aiohttp import web
from pydantic import BaseModel

from gcs.bridges.commands import CommandHandler, execute

log = logging.getLogger("gcs.livemap")

ASSETS = {"/": ("index.html", "text/html"), "/app.js": ("app.js", "text/javascript"),
          "/style.css": ("style.css", "text/css")}


@dataclass
class LiveMap:
    host: str = "127.0.0.1"
    port: int = 8080
    queue_size: int = 256
    handler: CommandHandler | None = None
    dropped: int = 0
    _latest: dict[str, str] = field(default_factory=dict)
    _clients: set[asyncio.Queue[str]] = field(default_factory=set)
    _bound_port: int | None = None
    _ready: asyncio.Event = field(default_factory=asyncio.Event)
    _runner: web.AppRunner | None = None

    # ------------------------------------------------------------------ the mission's side
    def publish(self, suffix: str, message: BaseModel, *, qos: int = 0, retain: bool = False) -> None:
        """Remember the newest ``message`` of ``suffix`` and push it to every open page."""
        event = json.dumps({"topic": suffix, "message": json.loads(message.model_dump_json())})
        self._latest[suffix] = event
        for q in self._clients:
            if q.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
                self.dropped += 1
            q.put_nowait(event)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self._bound_port or self.port}/"

    async def ready(self) -> int:
        """Wait until the server listens; returns the bound port (useful with port 0)."""
        await self._ready.wait()
        assert self._bound_port is not None
        return self._bound_port

    # ------------------------------------------------------------------ the server's task
    async def start(self) -> int:
        """Bind and listen (raises OSError, e.g. for a port in use); returns the bound port."""
        app = web.Application()
        for path in ASSETS:
            app.router.add_get(path, self._asset)
        app.router.add_get("/events", self._events)
        app.router.add_get("/api/snapshot", self._snapshot)
        app.router.add_post("/api/cmd/{verb}", self._command)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False, shutdown_timeout=0.5)
        await self._runner.setup()
        try:
            site = web.TCPSite(self._runner, self.host, self.port)
            await site.start()
        except BaseException:
            await self._runner.cleanup()
            self._runner = None
            raise
        sockets = site._server.sockets if site._server else []
        self._bound_port = sockets[0].getsockname()[1] if sockets else self.port
        self._ready.set()
        log.info("live map on %s", self.url)
        return self._bound_port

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
        origin = request.headers.get("Origin")
        if origin is not None and origin != f"{request.scheme}://{request.host}":
            return web.json_response({"ok": False, "error": f"origin {origin} may not command"}, status=403)
        if request.content_type != "application/json":
            return web.json_response({"ok": False, "error": "Content-Type must be application/json"}, status=415)
        result = await execute(verb, await request.read(), self.handler, source="HTTP")
        return web.json_response(json.loads(result.model_dump_json()), status=200 if result.ok else 400)

    async def _snapshot(self, request: web.Request) -> web.Response:
        return web.json_response({k: json.loads(v)["message"] for k, v in self._latest.items()})

    async def _events(self, request: web.Request) -> web.StreamResponse:
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-cache"})
        await resp.prepare(request)
        q: asyncio.Queue[str] = asyncio.Queue(self.queue_size)
        for event in list(self._latest.values()):
            if not q.full():
                q.put_nowait(event)
        self._clients.add(q)
        try:
            while True:
                try:
                    event = await asyncio.wait_for(q.get(), timeout=15.0)
                except TimeoutError:
                    await resp.write(b": keep-alive\n\n")
                    continue
                if not event:
                    break
                await resp.write(f"data: {event}\n\n".encode())
        except ConnectionResetError:
            pass  # the page went away
        finally:
            self._clients.discard(q)
        return resp
