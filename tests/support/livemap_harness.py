"""A fake mission for the live-map tests: what the GCS publishes while it flies, without a GCS.

Shared by the page tests (tests/browser/test_livemap.py) and the authenticated-page tests
(tests/browser/test_livemap_browser_auth.py): both need a map with vehicles that move and something to draw.
"""

from __future__ import annotations

import asyncio
import math
import time

from gcs.bridges.livemap import LiveMap
from gcs.bridges.messages import Layout, Status, Track, Tracks, VehicleReport


async def feed(lm: LiveMap) -> None:
    """Three vehicles circling over a 400 m region at depths 1..3, and eight tracks."""
    lm.publish("layout", Layout(time=time.time(), length=400.0, width=400.0, eps=4, z0=10.0), retain=True)
    step = 0
    while True:
        for i in range(3):
            a = step * 0.08 + i * 2.0
            lm.publish(
                f"vehicles/{i + 1}/state",
                VehicleReport(
                    time=time.time(),
                    sysid=i + 1,
                    mode="OFFBOARD",
                    armed=True,
                    landed=False,
                    x=200 + 120 * math.cos(a),
                    y=200 + 120 * math.sin(a),
                    z=40.0 / (i + 1),
                    node=[0, 2, 10][i],
                    depth=i + 1,
                    battery=0.8,
                ),
                retain=True,
            )
        lm.publish(
            "targets",
            Tracks(
                time=time.time(),
                step=step,
                targets=[
                    Track(id=j, x=40 + 40 * j, y=100 + 20 * j + step % 50, seen=True, position_std=4.0)
                    for j in range(8)
                ],
            ),
        )
        lm.publish(
            "status",
            Status(time=time.time(), state="flying", step=step, steps=100, alpha=0.5, vehicles=3),
            retain=True,
        )
        step += 1
        await asyncio.sleep(0.05)  # pacing: the fake mission publishes at 20 Hz
