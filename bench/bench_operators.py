"""Flood the live map with what an attacker on its port can send; report rates, log lines and memory.

Unauthenticated commands, forged Hosts and event streams beyond the limit, over loopback HTTP,
against a LiveMap with a token and the bridges' log rate limit installed as ``gcs serve`` does.
Prints requests per second, log lines written versus suppressed, and the resident memory growth.

    PYTHONPATH=. .venv/bin/python bench/bench_operators.py [--requests 20000] [--streams 200]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import resource
import time

import aiohttp

from gcs.bridges.livemap import LiveMap
from gcs.bridges.loglimit import install

TOKEN = "0123456789abcdef0123456789abcdef"


def rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class Count(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.lines += 1


async def main(requests: int, streams: int, concurrency: int) -> None:
    logging.getLogger().setLevel(logging.INFO)
    counter = Count()
    logging.getLogger().addHandler(counter)
    limits = install(10.0)
    lm = LiveMap(port=0, token=TOKEN, max_clients=16)
    server = asyncio.create_task(lm.run())
    port = await lm.ready()
    url = f"http://127.0.0.1:{port}"
    kinds = [
        {},
        {"Authorization": "Bearer wrong"},
        {"Host": f"evil.example:{port}"},
        {"Origin": "http://evil.example", "Authorization": f"Bearer {TOKEN}"},
    ]
    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=concurrency)) as http:

        async def one(i: int) -> int:
            async with http.post(
                f"{url}/api/cmd/land",
                data=b"{}",
                headers={"Content-Type": "application/json", **kinds[i % len(kinds)]},
            ) as r:
                await r.read()
                return r.status

        for i in range(200):  # warm up
            await one(i)
        before = rss_mib()
        t0 = time.perf_counter()
        codes: list[int] = []
        todo = iter(range(requests))

        async def worker() -> (
            None
        ):  # a fixed number of clients: the memory measured is the server's steady state
            for i in todo:
                codes.append(await one(i))

        await asyncio.gather(*(worker() for _ in range(concurrency)))
        elapsed = time.perf_counter() - t0
        after_posts = rss_mib()
        opened = [await http.get(f"{url}/events") for _ in range(16)]
        t1 = time.perf_counter()
        refused = 0
        for _ in range(streams):
            async with http.get(f"{url}/events") as r:
                refused += r.status == 503
        stream_elapsed = time.perf_counter() - t1
        for r in opened:
            r.close()
        after_streams = rss_mib()
    server.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await server
    suppressed = sum(limit.suppressed for limit in limits.values())
    print(
        f"{requests} hostile POSTs in {elapsed:.2f} s = {requests / elapsed:.0f}/s, "
        f"401: {codes.count(401)}, 403: {codes.count(403)}, other: {len(codes) - codes.count(401) - codes.count(403)}"
    )
    print(f"{streams} streams beyond the limit of 16: {refused} refused (503) in {stream_elapsed:.2f} s")
    print(f"log lines written {counter.lines}, suppressed {suppressed} (limit 10/s, burst 20 per logger)")
    print(
        f"RSS {before:.1f} MiB before, {after_posts:.1f} after the POSTs, {after_streams:.1f} after the streams"
    )
    print(f"stats: {lm.stats}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--requests", type=int, default=20_000)
    ap.add_argument("--streams", type=int, default=200)
    ap.add_argument("--concurrency", type=int, default=20)
    a = ap.parse_args()
    asyncio.run(main(a.requests, a.streams, a.concurrency))
