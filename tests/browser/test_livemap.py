"""The live map in headless Chromium: the page loads, shows the vehicles moving, and draws them."""

from __future__ import annotations

import asyncio
import io
import json
import math
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from cdp import Browser
from livemap_harness import feed
from PIL import Image
from waiting import cancelled

from gcs.bridges.livemap import LiveMap
from gcs.bridges.messages import CommandRequest, Layout
from gcs.bridges.operator_commands import CommandRefused

pytestmark = pytest.mark.browser

DEPTH_RGB = {1: (0x6A, 0x3D, 0x9A), 2: (0x1F, 0x78, 0xB4), 3: (0x33, 0xA0, 0x2C)}


def colour_pixels(png: bytes, rgb: tuple[int, int, int], tol: int = 40) -> int:
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
    return int((np.abs(pixels - np.array(rgb, dtype=np.int16)) <= tol).all(axis=-1).sum())


def test_live_map_loads_and_shows_vehicles_moving(tmp_path):
    async def scenario():
        lm = LiveMap(port=0)
        server = asyncio.create_task(lm.run())
        port = await lm.ready()
        feeder = asyncio.create_task(feed(lm))
        try:
            html = await asyncio.to_thread(lambda: urllib.request.urlopen(f"http://127.0.0.1:{port}/").read())
            assert b"live map" in html and b"cdn" not in html.lower()
            async with Browser() as browser:
                await browser.goto(f"http://127.0.0.1:{port}/")
                await browser.wait_for("document.querySelectorAll('#vehicles tbody tr').length === 3")
                before = await browser.evaluate("Object.values(liveMapState.vehicles).map(v => [v.x, v.y])")
                await browser.wait_for(  # every vehicle has moved on the page
                    f"(b => Object.values(liveMapState.vehicles).every((v, i) => Math.hypot(v.x - b[i][0], "
                    f"v.y - b[i][1]) > 5.0))({json.dumps(before)})"
                )
                after = await browser.evaluate("Object.values(liveMapState.vehicles).map(v => [v.x, v.y])")
                table = await browser.evaluate("document.querySelector('#vehicles tbody').innerText")
                summary = await browser.evaluate("document.getElementById('summary').textContent")
                shot = await browser.screenshot(tmp_path / "map.png")
        finally:
            await cancelled(feeder, server)
        return before, after, table, summary, shot.read_bytes()

    before, after, table, summary, png = asyncio.run(scenario())
    moved = [math.dist(a, b) for a, b in zip(before, after)]
    assert all(d > 5.0 for d in moved), moved  # every vehicle moved on the page
    assert "OFFBOARD" in table and "flying" in summary and "tracked 8/8" in summary
    # the screenshot shows the footprints in their depth colours (blended on white) and the tracks in red
    for d, rgb in DEPTH_RGB.items():
        faded = tuple(int(c * 0.33 + 255 * 0.67) for c in rgb)
        assert colour_pixels(png, rgb) + colour_pixels(png, faded, tol=30) > 200, (
            f"depth {d} footprint not drawn"
        )
    assert colour_pixels(png, (0xD6, 0x27, 0x28)) > 50, "tracks not drawn"


def test_commands_from_the_page_are_validated_and_answered():
    """The page's buttons post the MQTT commands' payloads; bad ones never reach the mission."""
    calls: list[tuple[str, float | None]] = []

    async def handler(verb: str, req: CommandRequest) -> None:
        if verb == "resume":
            raise CommandRefused("the mission is not paused")
        calls.append((verb, req.alpha))

    def post(port: int, verb: str, body: bytes, headers: dict[str, str]) -> tuple[int, dict]:
        req = urllib.request.Request(f"http://127.0.0.1:{port}/api/cmd/{verb}", data=body, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=5) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())

    async def scenario():
        lm = LiveMap(port=0, handler=handler)
        server = asyncio.create_task(lm.run())
        port = await lm.ready()
        lm.publish("layout", Layout(time=time.time(), length=400.0, width=400.0, eps=4, z0=10.0), retain=True)
        shown = {}
        try:
            async with Browser() as browser:
                await browser.goto(f"http://127.0.0.1:{port}/")
                await browser.wait_for(
                    "window.liveMapState !== undefined"
                )  # app.js ran: the buttons have handlers
                for verb, alpha in [
                    ("pause", None),
                    ("set_alpha", "0.3"),
                    ("set_alpha", "7"),
                    ("resume", None),
                ]:
                    if alpha is not None:
                        await browser.evaluate(f"document.getElementById('alpha').value = '{alpha}'")
                    await browser.evaluate(f"document.getElementById('cmd-{verb}').click()")
                    shown[(verb, alpha)] = await browser.wait_for(
                        f"(t => t.startsWith('{verb}: ') && t !== '{verb}: sent' && t)"
                        f"(document.getElementById('cmd-result').textContent)"
                    )
            page = {"Origin": f"http://127.0.0.1:{port}"}  # as the page's fetch() sends it
            json_ = {"Content-Type": "application/json", **page}
            outside = [
                await asyncio.to_thread(post, port, "land", b"{}", {"Content-Type": "text/plain", **page}),
                await asyncio.to_thread(
                    post, port, "land", b"{}", {**json_, "Origin": "http://evil.example"}
                ),
                await asyncio.to_thread(post, port, "land", b"[1]", json_),
                await asyncio.to_thread(post, port, "rtl", b'{"request_id": "r"}', json_),
                # no Origin and no token configured: not the page, so no command
                # (tests/integration/test_livemap_auth.py)
                await asyncio.to_thread(post, port, "land", b"{}", {"Content-Type": "application/json"}),
            ]
        finally:
            await cancelled(server)
        return shown, outside

    shown, outside = asyncio.run(scenario())
    assert shown[("pause", None)] == "pause: ok" and shown[("set_alpha", "0.3")] == "set_alpha: ok"
    assert "less than or equal to 1" in shown[("set_alpha", "7")]
    assert "not paused" in shown[("resume", None)]
    assert [code for code, _ in outside] == [415, 403, 400, 200, 401]
    assert outside[3][1]["ok"] and outside[3][1]["request_id"] == "r"
    assert calls == [("pause", None), ("set_alpha", 0.3), ("rtl", None)]  # only the valid ones, in order
