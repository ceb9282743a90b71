"""The impairment proxy through real UDP on loopback: an echo server behind it, clients in front.

In-process (one event loop, real sockets) for the counting tests; the ``sim_vehicles proxy``
process for the CLI: its ready line, a SIGUSR1 outage, its counters and its refusals.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import time

import pytest
from mav_peer import closing_all
from waiting import Deadline, until

from sim_vehicles.netem.impairment import Impairment
from sim_vehicles.netem.model import DOWN, UP, DirectionModel, stream
from sim_vehicles.netem.proxy import UdpProxy

pytestmark = pytest.mark.integration

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


class Echo(asyncio.DatagramProtocol):
    """The server: sends every datagram back to where it came from, and remembers the sources."""

    def __init__(self) -> None:
        self.sources: set = set()
        self.received = 0

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data, addr) -> None:
        self.received += 1
        self.sources.add(addr)
        self.transport.sendto(data, addr)


class Client(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.got: list[tuple[int, float]] = []  # (sequence number, arrival loop time)

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data, addr) -> None:
        self.got.append((struct.unpack(">I", data[:4])[0], asyncio.get_running_loop().time()))


async def rig(up: Impairment, down: Impairment, seed: int = 1, clients: int = 1):
    loop = asyncio.get_running_loop()
    server_t, echo = await loop.create_datagram_endpoint(Echo, local_addr=("127.0.0.1", 0))
    server = server_t.get_extra_info("sockname")[:2]
    proxy = UdpProxy(
        ("127.0.0.1", 0),
        server,
        DirectionModel(up, stream(seed, UP)),
        DirectionModel(down, stream(seed, DOWN)),
    )
    addr = await proxy.start()
    cs = []
    for _ in range(clients):
        _, c = await loop.create_datagram_endpoint(Client, remote_addr=addr)
        cs.append(c)
    return proxy, server_t, echo, cs


async def pump(c: Client, n: int, gap: float, tag: int = 0) -> dict[int, float]:
    """Send ``n`` numbered datagrams every ``gap`` s; returns their send times."""
    loop = asyncio.get_running_loop()
    sent = {}
    for i in range(n):
        sent[i] = loop.time()
        c.transport.sendto(struct.pack(">II", i, tag) + b"x" * 40)
        await asyncio.sleep(gap)  # pacing of the sender, not a synchronisation
    return sent


def test_loss_both_ways_counts_and_rates():
    async def body():
        proxy, st, echo, (c,) = await rig(Impairment(loss=0.2), Impairment(loss=0.2))
        with closing_all(proxy, st):
            n = 1500
            await pump(c, n, 0.0005)
            up, down = proxy.models[UP].stats, proxy.models[DOWN].stats
            await until(
                lambda: echo.received == up.sent, "every datagram the proxy let up to reach the server", 10
            )
            await until(
                lambda: down.received == echo.received and len(c.got) == down.sent,
                "the echoes the proxy let down to reach the client",
                10,
            )
            assert up.received == n and 0.15 < up.lost / n < 0.25
            assert 0.15 < down.lost / down.received < 0.25
            assert len(c.got) == pytest.approx(n * 0.8 * 0.8, rel=0.1)

    asyncio.run(asyncio.wait_for(body(), 60))


def test_same_seed_same_datagrams_through_the_wire():
    """Two proxies with one seed drop the very same datagrams of the same sequence; another seed does not."""

    async def delivered(seed: int) -> set[int]:
        proxy, st, _, (c,) = await rig(Impairment(loss=0.3, burst=None), Impairment(), seed=seed)
        with closing_all(proxy, st):
            await pump(c, 400, 0.0005)
            up = proxy.models[UP].stats
            await until(lambda: len(c.got) == up.sent, "the echoes of every datagram let through", 10)
            return {i for i, _ in c.got}

    async def body():
        a, b, other = await delivered(11), await delivered(11), await delivered(12)
        assert a == b and 0.6 * 400 < len(a) < 0.8 * 400
        assert a != other

    asyncio.run(asyncio.wait_for(body(), 60))


def test_delay_jitter_and_reordering_are_measured_on_the_wire():
    async def body():
        proxy, st, _, (c,) = await rig(
            Impairment(delay_s=0.05, jitter_s=0.025, reorder=0.1, reorder_gap_s=0.1), Impairment()
        )
        with closing_all(proxy, st):
            sent = await pump(c, 300, 0.005)
            await until(lambda: len(c.got) == 300, "all 300 echoes (no loss configured)", 20)
            rtt = sorted(t - sent[i] for i, t in c.got)
            assert rtt[0] >= 0.025  # nothing faster than delay - jitter
            assert (
                0.04 < rtt[len(rtt) // 2] < 0.25
            )  # the median near the 50 ms delay (plus scheduling under load)
            order = [i for i, _ in c.got]
            inversions = sum(1 for a, b in itertools.pairwise(order) if b < a)
            assert inversions >= 10  # 10 % held back 100 ms -> overtaken by ~20 later ones each
            assert proxy.models[UP].stats.reordered == pytest.approx(30, abs=20)

    asyncio.run(asyncio.wait_for(body(), 60))


def test_each_client_gets_its_own_upstream_address_and_its_own_replies():
    async def body():
        proxy, st, echo, cs = await rig(Impairment(), Impairment(), clients=3)
        with closing_all(proxy, st):
            for k, c in enumerate(cs):
                await pump(c, 5, 0.001, tag=k)
            await until(lambda: all(len(c.got) == 5 for c in cs), "5 echoes at each of 3 clients", 10)
            assert len(echo.sources) == 3  # the server sees three peers, as without the proxy
            assert len(proxy.flows) == 3

    asyncio.run(asyncio.wait_for(body(), 30))


def test_a_spray_from_many_source_ports_does_not_grow_the_flows():
    async def body():
        from sim_vehicles.netem.proxy import MAX_FLOWS

        proxy, st, echo, _ = await rig(Impairment(), Impairment(), clients=0)
        loop = asyncio.get_running_loop()
        sockets = []
        try:
            for _ in range(MAX_FLOWS + 44):
                t, _c = await loop.create_datagram_endpoint(Client, remote_addr=proxy.address)
                sockets.append(t)
                t.sendto(b"\x00\x00\x00\x01spray")
            await until(
                lambda: echo.received >= MAX_FLOWS, f"{MAX_FLOWS} sprayed datagrams at the server", 20
            )
            assert len(proxy.flows) <= MAX_FLOWS
        finally:
            for t in sockets:
                t.close()
            proxy.close(), st.close()

    asyncio.run(asyncio.wait_for(body(), 60))


# 10 datagrams take about 10 ms to send; the outage is 40x the worst stall measured under load (45 ms).
OUTAGE_S = 2.0


def test_outage_started_at_run_time_stops_everything_then_lets_it_pass_again():
    async def body():
        proxy, st, echo, (c,) = await rig(Impairment(), Impairment())
        with closing_all(proxy, st):
            await pump(c, 10, 0.001)
            await until(lambda: len(c.got) == 10, "10 echoes before the outage", 10)
            proxy.start_outage(OUTAGE_S)
            t0 = time.monotonic()
            await pump(c, 10, 0.001)
            assert time.monotonic() - t0 < OUTAGE_S, (
                "the machine was too slow to send 10 datagrams inside the outage"
            )
            assert echo.received == 10 and proxy.models[UP].stats.outage == 10
            await until(
                lambda: not proxy.models[UP].in_outage(proxy.now()), f"the end of the {OUTAGE_S} s outage", 30
            )
            await pump(c, 10, 0.001)
            await until(lambda: len(c.got) == 20, "10 echoes after the outage", 10)

    asyncio.run(asyncio.wait_for(body(), 30))


# ----------------------------------------------------------------------------- the process


class BlockingEcho:
    """A plain-socket echo server the test drives itself: ``receive_until`` reads (and echoes) until told."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.got: list[bytes] = []

    def receive_until(self, cond, timeout: float, what: str) -> None:
        deadline = Deadline(timeout, what)
        while not cond():
            deadline.check()
            try:
                data, addr = self.sock.recvfrom(100)
            except TimeoutError:
                continue
            self.got.append(data)
            self.sock.sendto(data, addr)


def test_cli_proxy_process_forwards_outage_on_sigusr1_and_reports_counters(tmp_path):
    """Down-loss 0.5 (echoes), no up-loss: what reaches the server tells exactly what the proxy has handled."""
    server = BlockingEcho()
    stats = tmp_path / "stats.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_vehicles.cli",
            "proxy",
            "--listen",
            "127.0.0.1:0",
            "--to",
            f"127.0.0.1:{server.port}",
            "--down-loss",
            "0.5",
            "--seed",
            "3",
            "--outage-on-signal",
            "1",
            "--stats",
            str(stats),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(0.05)
    sent = 0

    def send(tag: bytes) -> None:
        nonlocal sent
        client.sendto(tag, listen)
        sent += 1

    try:
        line = proc.stdout.readline()
        m = re.search(rf"listening on udp 127.0.0.1:(\d+) -> 127.0.0.1:{server.port} seed 3", line)
        assert m, line + proc.stderr.read()
        listen = ("127.0.0.1", int(m.group(1)))
        for i in range(200):
            send(b"a%d" % i)
        server.receive_until(
            lambda: len(server.got) == 200, 20, "the 200 datagrams at the server (no up-loss)"
        )
        echoes = set()
        end = time.monotonic() + 20
        while time.monotonic() < end and len(echoes) < 60:
            try:
                echoes.add(client.recv(100))
            except TimeoutError:
                pass
        assert 60 <= len(echoes) < 140  # half of the echoes came back, roughly
        proc.send_signal(signal.SIGUSR1)
        while "outage at" not in (line := proc.stdout.readline()):
            assert line, "the proxy exited instead of announcing the outage"
        for i in range(100):
            send(b"b%d" % i)
        n = len(server.got)
        deadline = time.monotonic() + 20
        while len(server.got) == n:  # a marker every 50 ms until the 1 s outage is over and one gets through
            assert time.monotonic() < deadline, "no marker got through within 20 s of a 1 s outage"
            send(b"marker")
            try:
                server.got.append(server.sock.recvfrom(100)[0])
            except TimeoutError:
                pass
        send(b"last")  # the proxy handles datagrams in order: once this one is through, all were
        server.receive_until(lambda: server.got[-1] == b"last", 20, "the last datagram at the server")
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert not any(g.startswith(b"b") for g in server.got)  # nothing sent inside the outage arrived
        up = json.loads(stats.read_text())["up"]
        assert up["received"] == sent
        assert up["outage"] >= 100 and up["outage"] + up["sent"] == sent and up["sent"] == len(server.got)
        assert "stopped after" in out
    finally:
        client.close(), server.sock.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cli_refuses_bad_flags_one_line_each_exit_2():
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim_vehicles.cli",
            "proxy",
            "--listen",
            "127.0.0.1:0",
            "--to",
            "127.0.0.1:70000",
            "--loss",
            "1.5",
            "--down-burst",
            "0.1",
            "--delay-ms",
            "10",
            "--jitter-ms",
            "30",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env=ENV,
        check=False,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert "Traceback" not in r.stderr
    assert any("--to = '127.0.0.1:70000': port 70000 is outside 1..65535" in x for x in lines)
    assert any("loss = 1.5" in x for x in lines)
    assert any("--down-burst = '0.1'" in x for x in lines)
    assert all(x.startswith("sim_vehicles proxy: ") for x in lines)
