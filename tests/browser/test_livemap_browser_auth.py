"""The authenticated live map in headless Chromium: the token opens it, nothing else does.

A GCS map with a token for commands and viewing.  In the real browser: the page opened with
``#token=...`` shows the vehicles, drops the token from the address bar and commands; without the
token it shows nothing and its commands are refused (401); entering the token in the page's field
brings the map back.  DNS rebinding is emulated with Chromium's resolver rules (``evil.example`` ->
127.0.0.1): the map under that name is refused (403), and a hostile page on another port of that
name cannot command it (its cross-origin posts get 403 and never reach the mission).
"""

from __future__ import annotations

import asyncio

import pytest
from aiohttp import web
from cdp import Browser
from livemap_harness import feed
from mqtt_broker import free_port
from waiting import cancelled

from gcs.bridges.livemap import LiveMap
from gcs.bridges.messages import CommandRequest

pytestmark = pytest.mark.browser

TOKEN = "7d0c1b2a3f4e5d6c7b8a9f0e1d2c3b4a"
ROWS = "document.querySelectorAll('#vehicles tbody tr').length"


async def hostile_site(port: int) -> web.AppRunner:
    """Another web site (the attacker's), on another port of the rebound name."""

    async def page(request: web.Request) -> web.Response:
        return web.Response(text="<!doctype html><title>cats</title><p>cats</p>", content_type="text/html")

    app = web.Application()
    app.router.add_get("/", page)
    runner = web.AppRunner(app, access_log=None)
    await runner.setup()
    await web.TCPSite(runner, "127.0.0.1", port).start()
    return runner


def test_the_map_opens_with_the_token_only_and_refuses_rebinding_and_other_sites():
    calls: list[str] = []

    async def handler(verb: str, req: CommandRequest) -> None:
        calls.append(verb)

    async def click(browser: Browser, verb: str) -> str:
        await browser.evaluate("document.getElementById('cmd-result').textContent = ''")
        await browser.evaluate(f"document.getElementById('cmd-{verb}').click()")
        return await browser.wait_for(
            f"(t => t.startsWith('{verb}: ') && t !== '{verb}: sent' && t)"
            f"(document.getElementById('cmd-result').textContent)"
        )

    async def scenario():
        lm = LiveMap(port=0, handler=handler, token=TOKEN, token_view=True)
        server = asyncio.create_task(lm.run())
        port = await lm.ready()
        feeder = asyncio.create_task(feed(lm))
        evil_port = free_port()
        evil = await hostile_site(evil_port)
        out: dict = {}
        try:
            async with Browser(["--host-resolver-rules=MAP evil.example 127.0.0.1"]) as browser:
                home = f"http://127.0.0.1:{port}/"
                await browser.goto(f"{home}#token={TOKEN}")
                await browser.wait_for(f"{ROWS} === 3", timeout=30)
                out["address bar"] = await browser.evaluate("location.href")
                out["pause"] = await click(browser, "pause")

                await browser.evaluate("sessionStorage.clear()")  # a viewer without the token
                await browser.goto(home)
                await browser.wait_for(
                    "document.getElementById('access').textContent.includes('needs the token')", timeout=30
                )
                out["rows without token"] = await browser.evaluate(ROWS)
                out["land without token"] = await click(browser, "land")

                await browser.evaluate(
                    f"(f => {{ f.value = '{TOKEN}'; f.dispatchEvent(new Event('change')); }})"
                    "(document.getElementById('token'))"
                )
                await browser.wait_for(f"{ROWS} === 3", timeout=30)
                out["rows after typing it"] = 3

                await browser.goto(f"http://evil.example:{port}/")  # the map under the attacker's name
                out["rebound page"] = await browser.wait_for(
                    "document.body && document.body.innerText", timeout=30
                )

                await browser.goto(f"http://evil.example:{evil_port}/")
                await browser.wait_for("document.title === 'cats'", timeout=30)
                forbidden = lm.stats.forbidden
                await browser.evaluate(
                    "window.tries = [];"
                    f"for (const [type, mode] of [['text/plain', 'no-cors'], ['application/json', 'cors']])"
                    f"  fetch('http://127.0.0.1:{port}/api/cmd/land', {{method: 'POST', mode, body: '{{}}',"
                    "        headers: {'Content-Type': type}})"
                    "    .then(r => window.tries.push(type + ' ' + r.status), e => window.tries.push(type + ' ' + e));"
                )
                out["hostile posts"] = await browser.wait_for(
                    "window.tries.length === 2 && window.tries", timeout=30
                )
                out["forbidden by hostile"] = lm.stats.forbidden - forbidden
        finally:
            await cancelled(feeder, server)
            await evil.cleanup()
        return out, lm.stats

    out, stats = asyncio.run(scenario())
    assert TOKEN not in out["address bar"], out["address bar"]  # dropped from the URL (history, screen)
    assert out["pause"] == "pause: ok"
    assert out["rows without token"] == 0
    assert out["land without token"].startswith("land: not authorised"), out["land without token"]
    assert "is not a name of this ground station" in out["rebound page"], out["rebound page"]
    assert out["forbidden by hostile"] >= 1, (
        out
    )  # the simple POST reached us and got 403; the JSON one's preflight too
    assert calls == ["pause"], calls  # only the authenticated page's command reached the mission
    assert stats.unauthorized >= 2  # the token-less stream and the token-less land
