"""A UDP forwarder of our own, as ArduPilot's ``sim_vehicle.py`` puts MAVProxy between a SITL and the GCS.

``python tests/support/mav_forwarder.py --tcp 127.0.0.1:5760 [--tcp ...] --to 127.0.0.1:14550``: each TCP
upstream (a SITL's SERIAL0) gets its own UDP socket on 127.0.0.1 towards ``--to`` -- one MAVProxy per
vehicle, each with its own source port -- and bytes go both ways unparsed.  Like MAVProxy it also
speaks for itself: a HEARTBEAT of its own (sysid 255, component 230, MAV_TYPE_GCS) once a second to
both sides, which the GCS must not take for a vehicle.  Prints ``forwarding`` once every upstream is
connected; SIGINT/SIGTERM end it.  MAVProxy itself is not a test dependency (1.3 GB with opencv).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common

HEARTBEAT_SYSID, HEARTBEAT_COMPID = 255, 230


class Downstream(asyncio.DatagramProtocol):
    def __init__(self, writer: asyncio.StreamWriter) -> None:
        self.writer = writer

    def datagram_received(self, data: bytes, addr: object) -> None:
        self.writer.write(data)


async def carry(host: str, port: int, to: tuple[str, int], ready: asyncio.Queue) -> None:
    reader, writer = await asyncio.open_connection(host, port)
    loop = asyncio.get_running_loop()
    udp, _ = await loop.create_datagram_endpoint(
        lambda: Downstream(writer), local_addr=("127.0.0.1", 0), remote_addr=to
    )
    me = common.MAVLink(None, srcSystem=HEARTBEAT_SYSID, srcComponent=HEARTBEAT_COMPID)
    await ready.put(port)

    async def heartbeat() -> None:
        while True:
            frame = bytes(common.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(me))
            writer.write(frame)
            udp.sendto(frame)
            await asyncio.sleep(1.0)  # pacing: its own HEARTBEAT at 1 Hz, as MAVProxy sends it

    beat = asyncio.create_task(heartbeat())
    try:
        while data := await reader.read(65536):
            udp.sendto(data)
    finally:
        beat.cancel()
        udp.close()
        writer.close()


async def main(upstreams: list[tuple[str, int]], to: tuple[str, int]) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    ready: asyncio.Queue = asyncio.Queue()
    tasks = [asyncio.create_task(carry(h, p, to, ready)) for h, p in upstreams]
    for _ in upstreams:
        await ready.get()
    print("forwarding", flush=True)
    await stop.wait()
    for t in tasks:
        t.cancel()


def address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host, int(port)


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--tcp", action="append", required=True, type=address)
    parser.add_argument("--to", required=True, type=address)
    args = parser.parse_args()
    asyncio.run(main(args.tcp, args.to))
