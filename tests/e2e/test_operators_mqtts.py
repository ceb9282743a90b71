"""Authenticated MQTT: a real Mosquitto that requires TLS and a password, with the example ACL.

The broker runs ``config/mosquitto/gcs.conf`` and ``config/mosquitto/acl`` (paths and port
rewritten), with a CA and certificates made in the test.  Refused: anonymous clients, a wrong
password, plain TCP, a client that does not trust the broker's CA, a client without a certificate
where one is required.  Allowed, through the GCS's own credential loading: the bridge as user
``gcs``; and then the ACL holds: a viewer's command and a viewer's forged status are dropped by the
broker, an operator's command is answered.
"""

from __future__ import annotations

import asyncio
import gc
import os
import random
import ssl
import time
import uuid
from pathlib import Path

import aiomqtt
import pytest
from secure_broker import USERS, SecureBroker
from waiting import cancelled, until

from gcs.bridges.credentials import load_credentials
from gcs.bridges.messages import CommandRequest, CommandResult, Status, VehicleReport
from gcs.bridges.mqtt import MqttBridge
from gcs.config_gcs import BridgesConfig

pytestmark = pytest.mark.e2e
# The bridges' broker operations (TLS connect, subscribe) may take this long: the tests count connections
# (exactly one), and the product's 5 s would reconnect -- correctly -- when a loaded machine stalls the test.
OPERATION_S = 30.0
CANCEL_SWEEP = 150  # cancels of a refused bridge at varied moments


@pytest.fixture(scope="module")
def broker():
    with SecureBroker() as b:
        yield b


def secret_file(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text + "\n")
    p.chmod(0o600)
    return str(p)


def trusting(ca: str, cert: tuple[str, str] | None = None) -> ssl.SSLContext:
    ctx = ssl.create_default_context(cafile=ca)
    if cert:
        ctx.load_cert_chain(*cert)
    return ctx


def client(port: int, **kw) -> aiomqtt.Client:
    return aiomqtt.Client("127.0.0.1", port, identifier=f"t-{uuid.uuid4().hex[:10]}", timeout=10, **kw)


async def connects(port: int, **kw) -> str:
    """'ok' if the broker takes the connection, else the error (MqttError's text)."""
    try:
        async with client(port, **kw):
            return "ok"
    except aiomqtt.MqttError as exc:
        return str(exc) or type(exc).__name__


def test_the_broker_refuses_anonymous_wrong_password_plain_and_untrusted(broker):
    ca = broker.pki.ca_pem
    viewer = {"username": "viewer", "password": USERS["viewer"]}

    async def scenario() -> dict[str, str]:
        cases = {  # all at once: the refused ones end in a timeout, which need not add up
            "anonymous": connects(broker.port, tls_context=trusting(ca)),
            "wrong password": connects(
                broker.port, tls_context=trusting(ca), username="viewer", password="not-the-password"
            ),
            "other user's password": connects(
                broker.port, tls_context=trusting(ca), username="gcs", password=USERS["viewer"]
            ),
            "plain tcp": connects(broker.port, **viewer),
            "untrusted broker": connects(
                broker.port, tls_context=trusting(broker.pki.other_ca_pem), **viewer
            ),
            "no client cert": connects(broker.cert_port, tls_context=trusting(ca), **viewer),
            "viewer": connects(broker.port, tls_context=trusting(ca), **viewer),
            "viewer with cert": connects(
                broker.cert_port,
                tls_context=trusting(ca, (broker.pki.client_pem, broker.pki.client_key)),
                **viewer,
            ),
        }
        return dict(zip(cases, await asyncio.gather(*cases.values())))

    got = asyncio.run(scenario())
    assert got["viewer"] == "ok" and got["viewer with cert"] == "ok", got
    for case in ("anonymous", "wrong password", "other user's password"):
        assert "Not authorized" in got[case], (case, got[case])
    assert "CERTIFICATE_VERIFY_FAILED" in got["untrusted broker"], got["untrusted broker"]
    for case in ("plain tcp", "no client cert"):
        assert got[case] != "ok", (case, got[case])


async def gather(port: int, topic: str, until, ctx: ssl.SSLContext, user: str, timeout: float = 20.0):
    """Messages on ``topic`` as ``user`` until ``until(messages)`` holds (or the deadline: AssertionError)."""
    got: list[aiomqtt.Message] = []
    async with client(port, tls_context=ctx, username=user, password=USERS[user]) as c:
        await c.subscribe(topic, qos=1)
        try:
            async with asyncio.timeout(timeout):
                async for m in c.messages:
                    got.append(m)
                    if until(got):
                        return got
        except TimeoutError:
            raise AssertionError(
                f"{user} never got what was awaited on {topic}: {[str(m.topic) for m in got]}"
            )
    return got


def test_the_bridge_over_tls_with_a_password_and_the_acl(broker, tmp_path):
    """The GCS's credentials as an operator configures them; the ACL lets viewers read, never command."""
    cfg = BridgesConfig(
        mqtt=f"mqtts://127.0.0.1:{broker.port}",
        mqtt_username="gcs",
        mqtt_prefix="gcs",
        mqtt_password_file=secret_file(tmp_path, "pw", USERS["gcs"]),
        mqtt_ca_file=broker.pki.ca_pem,
    )
    creds = load_credentials(cfg, environ={})
    assert USERS["gcs"] not in repr(creds)  # a debug print or traceback does not show it
    calls: list[str] = []

    async def handler(verb: str, req: CommandRequest) -> None:
        calls.append(verb)

    bridge = MqttBridge(
        "127.0.0.1",
        broker.port,
        prefix="gcs",
        handler=handler,
        username=creds.mqtt_username,
        timeout=OPERATION_S,
        password=creds.mqtt_password,
        tls=creds.mqtt_tls,
    )
    assert USERS["gcs"] not in repr(bridge)
    ca = trusting(broker.pki.ca_pem)

    def status_of(ms) -> list[Status]:
        return [Status.model_validate_json(m.payload) for m in ms if str(m.topic) == "gcs/status"]

    async def scenario():
        task = asyncio.create_task(bridge.run())
        try:
            await until(lambda: bridge.stats.connected, "the bridge to connect over TLS with its password")
            bridge.publish("status", Status(time=time.time(), state="flying", step=7), qos=1, retain=True)
            bridge.publish(
                "vehicles/1/state",
                VehicleReport(
                    time=time.time(), sysid=1, mode="OFFBOARD", armed=True, landed=False, x=1.0, y=2.0, z=30.0
                ),
                retain=True,
            )
            assert await bridge.flush(20)
            seen = await gather(
                broker.port,
                "gcs/#",
                lambda ms: {str(m.topic) for m in ms} >= {"gcs/status", "gcs/vehicles/1/state"},
                ca,
                "viewer",
            )
            # the viewer tries to fly and to lie; the broker acknowledges and drops both (ACL)
            async with client(broker.port, tls_context=ca, username="viewer", password=USERS["viewer"]) as v:
                await v.publish("gcs/cmd/land", b"{}", qos=1)
                await v.publish(
                    "gcs/status", Status(time=time.time(), state="done").model_dump_json(), qos=1, retain=True
                )
            # the operator's command, sent after the viewer's was acknowledged, is answered
            async with client(
                broker.port, tls_context=ca, username="operator", password=USERS["operator"]
            ) as o:
                await o.subscribe("gcs/cmd/+/result", qos=1)
                await o.publish("gcs/cmd/pause", b'{"request_id": "op-1"}', qos=1)
                await o.publish(
                    "gcs/cmd/land/result", b'{"forged": true}', qos=1
                )  # not the operator's to write
                async with asyncio.timeout(20):
                    async for m in o.messages:
                        answer = CommandResult.model_validate_json(m.payload)
                        break
            late = await gather(broker.port, "gcs/status", lambda ms: len(ms) >= 1, ca, "viewer")
            return seen, answer, late
        finally:
            await cancelled(task)

    seen, answer, late = asyncio.run(scenario())
    assert [s.state for s in status_of(seen)] == ["flying"]
    assert answer.verb == "pause" and answer.ok and answer.request_id == "op-1", answer
    assert calls == ["pause"], calls  # the viewer's land never reached the GCS
    assert [(s.state, s.step) for s in status_of(late)] == [("flying", 7)]  # the forged "done" was dropped
    assert bridge.stats.connects == 1 and bridge.stats.commands == 1


def test_the_bridge_with_a_client_certificate_and_a_refused_password(broker, tmp_path):
    """Where the broker asks for a certificate, the configured one gets in; a wrong password never does."""
    key = tmp_path / "client.key"
    key.write_bytes(Path(broker.pki.client_key).read_bytes())
    key.chmod(0o600)
    good = BridgesConfig(
        mqtt=f"mqtts://127.0.0.1:{broker.cert_port}",
        mqtt_username="gcs",
        mqtt_password_file=secret_file(tmp_path, "pw", USERS["gcs"]),
        mqtt_ca_file=broker.pki.ca_pem,
        mqtt_cert_file=broker.pki.client_pem,
        mqtt_key_file=str(key),
    )
    bad = BridgesConfig(
        mqtt=f"mqtts://127.0.0.1:{broker.port}", mqtt_username="gcs", mqtt_ca_file=broker.pki.ca_pem
    )

    def bridge_for(cfg: BridgesConfig, environ: dict[str, str]) -> MqttBridge:
        c = load_credentials(cfg, environ=environ)
        return MqttBridge(
            "127.0.0.1",
            int(cfg.mqtt.rsplit(":", 1)[1]),
            prefix="gcs",
            username=c.mqtt_username,
            password=c.mqtt_password,
            tls=c.mqtt_tls,
            backoff_initial=0.05,
            backoff_max=0.2,
            timeout=OPERATION_S,
        )

    async def scenario():
        ok = bridge_for(good, {})
        refused = bridge_for(bad, {"GCS_MQTT_PASSWORD": "wrong-password"})  # the environment's, but wrong
        tasks = [asyncio.create_task(b.run()) for b in (ok, refused)]
        try:
            await until(
                lambda: ok.stats.connected and "Not authorized" in refused.stats.last_error,
                "the good bridge connected and the wrong password refused ('Not authorized')",
            )
        finally:
            await cancelled(*tasks)
        return ok, refused

    ok, refused = asyncio.run(scenario())
    assert ok.stats.connects == 1
    assert refused.stats.connects == 0 and not refused.stats.connected
    assert "wrong-password" not in refused.stats.last_error
    assert os.environ.get("GCS_MQTT_PASSWORD") is None  # the test never touched the real environment


def test_a_refused_bridge_ends_whenever_it_is_cancelled(broker):
    """A cancel that lands as the broker's refusal arrives is not lost: the bridge ends, every time.

    aiomqtt waits for the CONNACK with ``asyncio.wait_for``, which on Python 3.11 turns a cancel arriving
    with the refusal into the refusal (cpython#86296): the reconnect loop went on for ever and the GCS's
    shutdown with it (seen as a hung test).  A bridge retrying without pause is cancelled at many moments.
    """
    ca = trusting(broker.pki.ca_pem)

    async def scenario() -> list[int]:
        rng = random.Random(86296)
        hung: list[int] = []
        for attempt in range(CANCEL_SWEEP):
            bridge = MqttBridge(
                "127.0.0.1",
                broker.port,
                prefix="gcs",
                username="gcs",
                password="wrong-password",
                tls=ca,
                backoff_initial=0.0,
                backoff_max=0.0,
                timeout=OPERATION_S,
            )
            task = asyncio.create_task(bridge.run())
            await until(lambda: "Not authorized" in bridge.stats.last_error, "the broker's first refusal")  # noqa: B023 - awaited in this iteration
            for _ in range(rng.randrange(40)):  # a moment somewhere inside the next attempts
                await asyncio.sleep(0)  # not a wait: one loop turn, to place the cancel at a varied moment
            task.cancel()
            done, _ = await asyncio.wait([task], timeout=OPERATION_S)
            if not done:
                hung.append(attempt)
                await cancelled(task)  # a second cancel lands in the backoff's sleep
        await asyncio.get_running_loop().shutdown_default_executor()  # connects cut short by a cancel end...
        gc.collect()  # ...and their clients' sockets close while their loop still runs
        return hung

    assert asyncio.run(scenario()) == []
