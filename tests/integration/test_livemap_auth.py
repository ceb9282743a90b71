"""The live map's access policy over real loopback HTTP: token, Host allow-list, Origin, stream limit.

Every request goes to a real aiohttp server on 127.0.0.1 from a real HTTP client that sets the
headers an attacker would: no token, a wrong one, a DNS-rebinding Host (and the Origin that comes
with it), a foreign Origin, the literal ``null`` origin.  Each refusal is the expected status, is
counted, and never reaches the command handler; the authenticated paths work.
"""

from __future__ import annotations

import asyncio
import time

import aiohttp
import pytest
from waiting import cancelled, until

from gcs.bridges.access import AccessPolicy, split_host
from gcs.bridges.livemap import LiveMap
from gcs.bridges.messages import CommandRequest, Layout

pytestmark = pytest.mark.integration

TOKEN = "b1f0c3d2e5a4978601234567890abcdef"


def test_host_names_split_with_ports_and_ipv6():
    assert split_host("GCS.lan:8080") == ("gcs.lan", 8080)
    assert split_host("[::1]:81") == ("[::1]", 81)
    assert split_host("localhost") == ("localhost", None)
    assert split_host("x:http") == ("x", -1)
    policy = AccessPolicy.for_server("0.0.0.0", 8080, ["gcs.lan"])
    assert policy.origin_allowed("http://gcs.lan:8080") and policy.origin_allowed("http://127.0.0.1:8080")
    for bad in (
        "http://gcs.lan:8081",
        "http://evil.example:8080",
        "null",
        "file://",
        "http://gcs.lan:8080/x",
    ):
        assert not policy.origin_allowed(bad), bad


async def serving(lm: LiveMap, body):
    server = asyncio.create_task(lm.run())
    port = await lm.ready()
    try:
        async with aiohttp.ClientSession() as http:
            return await body(http, port)
    finally:
        await cancelled(server)


async def post(
    http: aiohttp.ClientSession, port: int, verb: str, headers: dict[str, str]
) -> tuple[int, dict, dict]:
    async with http.post(
        f"http://127.0.0.1:{port}/api/cmd/{verb}",
        data=b"{}",
        headers={"Content-Type": "application/json", **headers},
    ) as r:
        return r.status, await r.json(), dict(r.headers)


def test_commands_need_the_token_and_forged_host_or_origin_get_403():
    calls: list[str] = []

    async def handler(verb: str, req: CommandRequest) -> None:
        calls.append(verb)

    lm = LiveMap(port=0, handler=handler, token=TOKEN, hosts=("gcs.field.lan",))

    async def body(http, port):
        ok = {"Authorization": f"Bearer {TOKEN}"}
        here = f"127.0.0.1:{port}"
        cases = {
            "no token": await post(http, port, "land", {}),
            "no token, page origin": await post(http, port, "land", {"Origin": f"http://{here}"}),
            "wrong token": await post(http, port, "land", {"Authorization": "Bearer " + "x" * len(TOKEN)}),
            "token as basic": await post(http, port, "land", {"Authorization": f"Basic {TOKEN}"}),
            "rebinding": await post(
                http,
                port,
                "land",
                {**ok, "Host": f"evil.example:{port}", "Origin": f"http://evil.example:{port}"},
            ),
            "foreign origin": await post(http, port, "land", {**ok, "Origin": "http://evil.example"}),
            "other local port": await post(http, port, "land", {**ok, "Origin": "http://127.0.0.1:1"}),
            "null origin": await post(http, port, "land", {**ok, "Origin": "null"}),
            "wrong port in host": await post(http, port, "land", {**ok, "Host": "127.0.0.1:1"}),
            "token, no origin": await post(http, port, "pause", ok),
            "token, page origin": await post(http, port, "resume", {**ok, "Origin": f"http://{here}"}),
            "allowed name": await post(
                http,
                port,
                "set_alpha",
                {**ok, "Host": f"gcs.field.lan:{port}", "Origin": f"http://gcs.field.lan:{port}"},
            ),
        }
        async with http.get(f"http://127.0.0.1:{port}/", headers={"Host": f"evil.example:{port}"}) as r:
            page_rebound = r.status
        async with http.get(f"http://127.0.0.1:{port}/api/snapshot") as r:
            snapshot = r.status  # viewing needs no token unless http_token_view
        return cases, page_rebound, snapshot

    cases, page_rebound, snapshot = asyncio.run(serving(lm, body))
    status = {k: v[0] for k, v in cases.items()}
    assert status == {
        "no token": 401,
        "no token, page origin": 401,
        "wrong token": 401,
        "token as basic": 401,
        "rebinding": 403,
        "foreign origin": 403,
        "other local port": 403,
        "null origin": 403,
        "wrong port in host": 403,
        "token, no origin": 200,
        "token, page origin": 200,
        "allowed name": 400,  # 400: set_alpha without alpha
    }, status
    assert cases["no token"][2]["WWW-Authenticate"].startswith("Bearer")
    assert "evil.example" in cases["rebinding"][1]["error"]
    assert page_rebound == 403 and snapshot == 200
    assert calls == ["pause", "resume"], calls  # nothing refused reached the mission
    assert lm.stats.unauthorized == 4 and lm.stats.forbidden == 6, lm.stats


def test_without_a_token_only_the_page_of_an_allowed_origin_commands():
    """Loopback without --http-token-file: the map page on this machine may command, a script may not."""
    calls: list[str] = []

    async def handler(verb: str, req: CommandRequest) -> None:
        calls.append(verb)

    async def body(http, port):
        return [
            (await post(http, port, "pause", {}))[0],  # curl: no Origin
            (await post(http, port, "pause", {"Origin": f"http://localhost:{port}"}))[0],
            (await post(http, port, "pause", {"Origin": "http://evil.example"}))[0],
        ]

    assert asyncio.run(serving(LiveMap(port=0, handler=handler), body)) == [401, 200, 403]
    assert calls == ["pause"]


def test_viewing_can_need_the_token_too():
    lm = LiveMap(port=0, token=TOKEN, token_view=True)
    lm.publish("layout", Layout(time=time.time(), length=100.0, width=100.0, eps=3, z0=10.0), retain=True)

    async def body(http, port):
        base = f"http://127.0.0.1:{port}"
        out = {}
        for path in ("/", "/app.js", "/api/snapshot", "/events"):
            async with http.get(base + path) as r:
                out[path] = r.status
        async with http.get(base + "/api/snapshot", headers={"Authorization": f"Bearer {TOKEN}"}) as r:
            out["snapshot with token"] = (r.status, sorted(await r.json()))
        return out

    out = asyncio.run(serving(lm, body))
    assert out == {
        "/": 200,
        "/app.js": 200,
        "/api/snapshot": 401,
        "/events": 401,
        "snapshot with token": (200, ["layout"]),
    }, out


def test_event_streams_are_bounded_and_counted():
    lm = LiveMap(port=0, max_clients=3)
    lm.publish("layout", Layout(time=time.time(), length=100.0, width=100.0, eps=3, z0=10.0), retain=True)

    def streams_open(n: int, what: str):
        return until(lambda: lm.stats.streams == n, what, detail=lambda: f"stats {lm.stats}")

    async def body(http, port):
        url = f"http://127.0.0.1:{port}/events"
        streams = []
        for _ in range(3):
            r = await http.get(url)
            assert r.status == 200
            assert (await r.content.readuntil(b"\n\n")).startswith(b"data: ")  # the retained layout
            streams.append(r)
        await streams_open(3, "3 streams open")
        async with http.get(url) as r:
            fourth = (r.status, r.headers.get("Retry-After"), (await r.json())["error"])
        streams.pop().close()  # a viewer leaves: its slot is free again
        await streams_open(2, "the closed stream released")
        r = await http.get(url)
        again = r.status
        r.close()
        for s in streams:
            s.close()
        await streams_open(0, "every stream released")
        return fourth, again

    fourth, again = asyncio.run(serving(lm, body))
    assert fourth[0] == 503 and fourth[1] == "5" and "limit" in fourth[2], fourth
    assert again == 200
    assert lm.stats.streams_refused == 1 and lm.stats.streams_peak == 3, lm.stats


def test_the_map_over_https_with_the_token(tmp_path):
    """HTTPS (a certificate of a CA made here): the token is not in clear; an http:// origin is a foreign one."""
    import ssl

    from secure_broker import make_pki

    from gcs.bridges.credentials import server_tls_context

    pki = make_pki(tmp_path / "pki")
    calls: list[str] = []

    async def handler(verb: str, req: CommandRequest) -> None:
        calls.append(verb)

    lm = LiveMap(port=0, handler=handler, token=TOKEN, tls=server_tls_context(pki.broker_pem, pki.broker_key))
    trust = ssl.create_default_context(cafile=pki.ca_pem)

    async def body(http, port):
        base = f"https://127.0.0.1:{port}"
        ok = {"Content-Type": "application/json", "Authorization": f"Bearer {TOKEN}"}
        out = {}
        async with http.get(base + "/", ssl=trust) as r:
            out["page"] = r.status
        for name, origin in [
            ("https origin", f"https://127.0.0.1:{port}"),
            ("http origin", f"http://127.0.0.1:{port}"),
        ]:
            async with http.post(
                base + "/api/cmd/pause", data=b"{}", ssl=trust, headers={**ok, "Origin": origin}
            ) as r:
                out[name] = r.status
        try:
            async with http.get(f"http://127.0.0.1:{port}/", timeout=aiohttp.ClientTimeout(total=10)) as r:
                out["plain http"] = r.status
        except aiohttp.ClientError as exc:
            out["plain http"] = type(exc).__name__
        try:
            async with http.get(base + "/", timeout=aiohttp.ClientTimeout(total=10)) as r:  # system CAs only
                out["untrusted"] = r.status
        except aiohttp.ClientError as exc:
            out["untrusted"] = type(exc).__name__
        return out

    out = asyncio.run(serving(lm, body))
    assert lm.url.startswith("https://")
    assert out["page"] == 200 and out["https origin"] == 200 and out["http origin"] == 403, out
    assert out["plain http"] != 200 and out["untrusted"] == "ClientConnectorCertificateError", out
    assert calls == ["pause"]
