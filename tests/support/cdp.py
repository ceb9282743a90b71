"""A tiny Chrome DevTools Protocol client for testing pages in Debian's headless Chromium.

Launches ``chromium --headless`` on a free loopback debugging port, opens one tab and offers
``evaluate`` and ``screenshot`` over the DevTools WebSocket (aiohttp's client; no browser download,
no extra test dependency).
"""

from __future__ import annotations

import asyncio
import base64
import itertools
import json
import shutil
import subprocess
import tempfile
import urllib.request
from collections.abc import Sequence
from pathlib import Path
from typing import Self

import aiohttp
from procs import free_port, stop_process
from waiting import until, wait_until

FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--remote-debugging-address=127.0.0.1",
    "--window-size=1200,850",
]


MISSING_BROWSER = (
    "no headless browser: neither 'chromium' nor 'chromium-browser' is on PATH. `make test` installs Debian's "
    "'chromium' package with apt-get (`make system-deps`, with sudo when not root); install it, or run the "
    "layers that need no browser: pytest -m 'not browser'"
)


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Browser:
    def __init__(self, extra_flags: Sequence[str] = ()) -> None:
        """``extra_flags``: more Chromium switches (e.g. ``--host-resolver-rules`` to emulate DNS rebinding)."""
        self.port = free_port()
        self.profile = tempfile.mkdtemp(prefix="chromium-")
        exe = chromium_path()
        if exe is None:
            raise RuntimeError(MISSING_BROWSER)
        self.proc = subprocess.Popen(
            [
                exe,
                *FLAGS,
                *extra_flags,
                f"--remote-debugging-port={self.port}",
                f"--user-data-dir={self.profile}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self._ids = itertools.count(1)
        self._ws_url: str | None = None
        self._ws: aiohttp.ClientWebSocketResponse | None = None
        self._session: aiohttp.ClientSession | None = None

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Block until the browser listens (its start-up is the expensive part: do it before timing matters)."""
        self._ws_url = self._page_ws_url(timeout)

    def _page_ws_url(self, timeout: float = 60.0) -> str:
        return wait_until(
            self._page, f"chromium to open its debugging port {self.port} with a page", timeout, poll=0.1
        )

    def _page(self) -> str | None:
        """The DevTools WebSocket URL of the first tab, or None while the browser does not answer yet."""
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list", timeout=1) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
        except OSError:
            return None
        return pages[0]["webSocketDebuggerUrl"] if pages else None

    async def __aenter__(self) -> Self:
        url = self._ws_url or await asyncio.to_thread(self._page_ws_url)
        self._session = aiohttp.ClientSession()
        self._ws = await self._session.ws_connect(url, max_msg_size=64 * 2**20)
        await self.call("Page.enable")
        return self

    async def __aexit__(self, *exc) -> None:
        if self._ws is not None:
            await self._ws.close()
        if self._session is not None:
            await self._session.close()
        self.stop()

    def stop(self) -> None:
        """End the browser process (idempotent)."""
        stop_process(self.proc)
        shutil.rmtree(self.profile, ignore_errors=True)

    async def call(self, method: str, **params) -> dict:
        assert self._ws is not None
        ident = next(self._ids)
        await self._ws.send_json({"id": ident, "method": method, "params": params})
        async with asyncio.timeout(60):
            while True:
                msg = json.loads((await self._ws.receive()).data)
                if msg.get("id") == ident:
                    if "error" in msg:
                        raise RuntimeError(f"{method}: {msg['error']}")
                    return msg.get("result", {})

    async def goto(self, url: str) -> None:
        await self.call("Page.navigate", url=url)

    async def evaluate(self, expression: str):
        result = await self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"page error: {result['exceptionDetails']}")
        return result["result"].get("value")

    async def wait_for(self, expression: str, timeout: float = 30.0):
        """Until the page's ``expression`` is truthy (a page error counts as not yet); its value."""
        return await until(
            lambda: self._value_or_none(expression), f"the page to satisfy {expression!r}", timeout, poll=0.1
        )

    async def _value_or_none(self, expression: str):
        try:
            return await self.evaluate(expression)
        except RuntimeError:
            return None

    async def screenshot(self, path: Path) -> Path:
        data = (await self.call("Page.captureScreenshot", format="png"))["data"]
        path.write_bytes(base64.b64decode(data))
        return path
