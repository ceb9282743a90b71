"""The MQTT bridge against a real broker on a free loopback port."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
import uuid

import aiomqtt
import pytest
from mqtt_broker import Broker, free_port
from waiting import cancelled, until

from gcs.bridges.messages import CommandRequest, CommandResult, Metrics, Status, VehicleReport
from gcs.bridges.mqtt import CommandRefused, MqttBridge, parse_mqtt_url

pytestmark = pytest.mark.integration


@pytest.fixture(params=["mosquitto", "amqtt"])
def broker(request):
    """Both brokers the tests may run on (amqtt is the fallback where Mosquitto is not installed)."""
    b = Broker(kind=request.param).start()
    yield b
    b.stop()


def state(sysid: int, x: float) -> VehicleReport:
    return VehicleReport(
        time=time.time(), sysid=sysid, mode="OFFBOARD", armed=True, landed=False, x=x, y=0.0, z=30.0
    )


async def collect(
    port: int,
    topic: str,
    count: int,
    timeout: float = 30.0,
    send=None,
    subscribed: asyncio.Event | None = None,
) -> list[aiomqtt.Message]:
    """Subscribe, optionally send (topic, payload) pairs, and gather ``count`` messages (or what came in time).

    ``subscribed`` is set once the broker has acknowledged the subscription, so a test publishes only then.
    """
    got: list[aiomqtt.Message] = []
    # A client id of our own: amqtt hands every empty-id client the same session (and its subscriptions).
    async with aiomqtt.Client("127.0.0.1", port, identifier=f"test-{uuid.uuid4().hex[:12]}") as client:
        await client.subscribe(topic, qos=1)
        if subscribed is not None:
            subscribed.set()
        for t, p in send or []:
            await client.publish(t, p, qos=1)
        with contextlib.suppress(asyncio.TimeoutError):
            async with asyncio.timeout(timeout):
                async for m in client.messages:
                    if not m.topic.matches(topic):
                        continue  # amqtt 0.12 sends a new client the retained messages of other clients' filters
                    got.append(m)
                    if len(got) >= count:
                        break
    return got


async def with_bridge(bridge: MqttBridge, body):
    task = asyncio.create_task(bridge.run())
    try:
        return await body()
    finally:
        await cancelled(task)


def test_url_parsing():
    assert parse_mqtt_url("mqtt://127.0.0.1:1884") == ("127.0.0.1", 1884, False)
    assert parse_mqtt_url("mqtt://broker") == ("broker", 1883, False)
    for bad in ("http://x", "mqtt://", "mqtt://h:99999"):
        with pytest.raises(ValueError):
            parse_mqtt_url(bad)


def test_state_and_metrics_arrive_and_validate(broker):
    bridge = MqttBridge("127.0.0.1", broker.port, prefix="t1")

    async def body():
        await until(lambda: bridge.stats.connected, "the bridge connected to the broker")
        bridge.publish("vehicles/1/state", state(1, 10.0), retain=True)
        bridge.publish("status", Status(time=time.time(), state="flying", step=3), qos=1, retain=True)
        await bridge.flush(5)
        # a late subscriber gets the retained state and status
        retained = await collect(broker.port, "t1/#", 2)
        subscribed = asyncio.Event()
        waiter = asyncio.create_task(collect(broker.port, "t1/metrics", 3, subscribed=subscribed))
        await asyncio.wait_for(subscribed.wait(), 30)
        for step in range(3):
            bridge.publish(
                "metrics", Metrics(time=time.time(), step=step, g_t=0.5, g=0.4, observed=2, targets=8)
            )
        return retained, await waiter

    retained, metrics = asyncio.run(with_bridge(bridge, body))
    by_topic = {str(m.topic): m.payload for m in retained}
    assert VehicleReport.model_validate_json(by_topic["t1/vehicles/1/state"]).x == 10.0
    assert Status.model_validate_json(by_topic["t1/status"]).state == "flying"
    assert [Metrics.model_validate_json(m.payload).step for m in metrics] == [0, 1, 2]
    assert bridge.stats.dropped == 0 and bridge.stats.published >= 5


def test_commands_are_validated_executed_and_answered(broker):
    calls: list[tuple[str, CommandRequest]] = []

    async def handler(verb: str, req: CommandRequest) -> None:
        if verb == "rtl":
            raise CommandRefused("no home position yet")
        calls.append((verb, req))

    bridge = MqttBridge("127.0.0.1", broker.port, prefix="t2", handler=handler)
    sends = [
        ("t2/cmd/set_alpha", json.dumps({"alpha": 0.25, "request_id": "a"})),
        ("t2/cmd/pause", ""),
        ("t2/cmd/set_alpha", json.dumps({"alpha": 7})),
        ("t2/cmd/set_alpha", "{not json"),
        ("t2/cmd/explode", "{}"),
        ("t2/cmd/land", json.dumps({"colour": "red"})),
        ("t2/cmd/rtl", "{}"),
    ]

    async def body():
        await until(lambda: bridge.stats.connected, "the bridge connected to the broker")
        return await collect(broker.port, "t2/cmd/+/result", len(sends), send=sends)

    results = asyncio.run(with_bridge(bridge, body))
    parsed = [CommandResult.model_validate_json(m.payload) for m in results]
    assert [(r.verb, r.ok) for r in parsed] == [
        ("set_alpha", True),
        ("pause", True),
        ("set_alpha", False),
        ("set_alpha", False),
        ("explode", False),
        ("land", False),
        ("rtl", False),
    ]
    assert parsed[0].request_id == "a"
    assert "alpha" in parsed[2].error and "less than or equal to 1" in parsed[2].error
    assert "malformed" in parsed[3].error and "unknown command" in parsed[4].error
    assert "colour" in parsed[5].error and "no home position" in parsed[6].error
    # only the valid commands reached the mission
    assert [(v, r.alpha) for v, r in calls] == [("set_alpha", 0.25), ("pause", None)]
    assert bridge.stats.command_errors == 5


def test_a_missing_broker_never_blocks_and_the_buffer_is_bounded():
    port = free_port()
    bridge = MqttBridge("127.0.0.1", port, prefix="t3", buffer=50, backoff_initial=0.05, backoff_max=0.2)
    broker = Broker(port)

    async def body():
        started = time.perf_counter()
        for i in range(500):
            bridge.publish(
                "metrics", Metrics(time=time.time(), step=i, g_t=0.0, g=0.0, observed=0, targets=1)
            )
        elapsed = time.perf_counter() - started
        await until(lambda: bridge.stats.last_error, "the bridge trying (and failing) to connect")
        assert not bridge.stats.connected and bridge.stats.connects == 0
        broker.start()
        try:
            subscribed = asyncio.Event()
            got = asyncio.create_task(collect(port, "t3/metrics", 1, subscribed=subscribed))
            await asyncio.wait_for(subscribed.wait(), 30)
            assert await bridge.flush(30), "the bridge never delivered its buffer to the broker"
            bridge.publish(
                "metrics", Metrics(time=time.time(), step=999, g_t=0.0, g=0.0, observed=0, targets=1)
            )
            messages = await got
            return elapsed, messages
        finally:
            broker.stop()

    elapsed, messages = asyncio.run(with_bridge(bridge, body))
    # 500 publishes while the broker is down: no waiting (one backoff of 0.05 s each would be 25 s)
    assert elapsed < 5.0, elapsed
    assert bridge.stats.dropped == 450  # bounded buffer of 50: the oldest went first
    assert messages and Metrics.model_validate_json(messages[0].payload).step >= 450


def test_broker_restart_mid_mission_resumes_and_restores_retained_state(broker):
    bridge = MqttBridge("127.0.0.1", broker.port, prefix="t4", backoff_initial=0.05, backoff_max=0.3)

    async def body():
        await until(lambda: bridge.stats.connected, "the bridge connected to the broker")
        bridge.publish("vehicles/7/state", state(7, 1.0), retain=True)
        await bridge.flush(5)
        broker.restart()  # no persistence: the broker forgets the retained state
        ticks = 0
        deadline = time.monotonic() + 30
        while bridge.stats.connects < 2 and time.monotonic() < deadline:
            bridge.publish(
                "metrics", Metrics(time=time.time(), step=ticks, g_t=0.1, g=0.1, observed=1, targets=1)
            )
            ticks += 1
            await asyncio.sleep(0.05)  # the "mission" keeps ticking while the broker is away
        await bridge.flush(5)
        return await collect(broker.port, "t4/vehicles/+/state", 1)

    messages = asyncio.run(with_bridge(bridge, body))
    assert bridge.stats.connects >= 2
    assert messages and VehicleReport.model_validate_json(messages[0].payload).sysid == 7
