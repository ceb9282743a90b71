"""Bench: the GCS's receive path alone, in microseconds of CPU per message, two code trees side by side.

What one received message costs the ground station before the mission sees it: the real UDP
socket under asyncio, the link (decode, signing verdict, dedup, address, tlog) and the handlers
``gcs serve`` registers (the fleet's state with its inbound checks and vehicle clock, the
command waiter).  A separate process sends a fleet's telemetry mix (HEARTBEAT, GLOBAL_POSITION_INT,
LOCAL_POSITION_NED, ATTITUDE, SYS_STATUS, EXTENDED_SYS_STATE, VFR_HUD, POSITION_TARGET_LOCAL_NED
from the autopilot, TARGET_RELATIVE from the camera) from one socket per vehicle, paced so that
the kernel drops little (what it drops is not counted); the receiver's own CPU time
(``time.process_time``) from its first message to the end of the backlog, divided by the messages, is the number.

Each tree runs in its own process with ``PYTHONPATH`` set to it, alternately, ``--rounds`` times:

    .venv/bin/python bench/bench_rx.py --trees /work/main /work/wt-perf [--messages 40000 --vehicles 200]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def frames(vehicles: int, per_vehicle: int) -> list[tuple[int, bytes]]:
    """(sysid, frame) in the order a fleet sends them: every vehicle's round of telemetry, round after round."""
    from vehicles.mavlink.dialect import load

    d = load()
    enc = {s: d.MAVLink(None, srcSystem=s, srcComponent=1) for s in range(1, vehicles + 1)}
    cam = {s: d.MAVLink(None, srcSystem=s, srcComponent=100) for s in range(1, vehicles + 1)}
    out: list[tuple[int, bytes]] = []
    k = 0
    while len(out) < vehicles * per_vehicle:
        k += 1
        for s in range(1, vehicles + 1):
            e, ms = enc[s], 1000 + 200 * k
            msgs = [
                (e, d.MAVLink_heartbeat_message(2, 12, 217, 4, 4, 3)),
                (
                    e,
                    d.MAVLink_global_position_int_message(
                        ms, 473977000 + s, 85456000 + k, 50000, 30000, 10, -5, 0, 9000
                    ),
                ),
                (e, d.MAVLink_local_position_ned_message(ms, 1.5 * s, 2.0 * k, -30.0, 0.1, 0.2, 0.0)),
                (e, d.MAVLink_attitude_message(ms, 0.01, 0.02, 1.5, 0.0, 0.0, 0.0)),
                (e, d.MAVLink_sys_status_message(0, 0, 0, 500, 12000, -1, 90, 0, 0, 0, 0, 0, 0)),
                (e, d.MAVLink_extended_sys_state_message(0, 2)),
                (e, d.MAVLink_vfr_hud_message(3.0, 3.0, 90, 50, 30.0, 0.0)),
                (
                    e,
                    d.MAVLink_position_target_local_ned_message(
                        ms, 1, 3576, 1.0, 2.0, -30.0, 0, 0, 0, 0, 0, 0, 0, 0
                    ),
                ),
                (
                    cam[s],
                    d.MAVLink_target_relative_message(
                        ms * 1000, 3, 0, 1.0, 2.0, 30.0, [0.5, 0.5, 0.5], 0.1, [1, 0, 0, 0], [1, 0, 0, 0], 0
                    ),
                ),
            ]
            for codec, m in msgs:
                out.append((s, bytes(m.pack(codec))))
                codec.seq = (codec.seq + 1) % 256
    return out[: vehicles * per_vehicle]


def send(port: int, vehicles: int, messages: int) -> None:
    """The sender process: one socket per vehicle, bursts small enough for the receiver's buffer."""
    data = frames(vehicles, -(-messages // vehicles))[:messages]
    socks = {s: socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for s in range(1, vehicles + 1)}
    for sock in socks.values():
        sock.bind(("127.0.0.1", 0))
    for i, (s, frame) in enumerate(data):
        socks[s].sendto(frame, ("127.0.0.1", port))
        if i % 100 == 99:
            time.sleep(0.01)  # ~10 000 datagrams/s at most (a 1000-vehicle fleet's telemetry)


async def receive(vehicles: int, messages: int) -> dict:
    """The receiver: the link and handlers as ``gcs serve`` wires them; CPU seconds per message."""
    from gcs.fleet.state import Fleet
    from gcs.records import TlogWriter
    from vehicles.clock import VehicleClock
    from vehicles.mavlink.dialect import load
    from vehicles.mavlink.link import MavLink
    from vehicles.mavlink.signing import Signing
    from vehicles.protocols.commands import Requester

    d = load()
    work = Path(tempfile.mkdtemp(prefix="bench-rx-"))
    tlog = TlogWriter(work / "rx.tlog")
    link = MavLink(d, 255, 190, 3.0, recorder=tlog, signing=Signing(None))
    fleet = Fleet(3.0, vehicle_clock=VehicleClock())
    link.add_handler(fleet.feed)
    Requester(link)
    fleet.detection_handlers.append(lambda sysid, msg: None)
    marks: dict[str, float] = {}

    def first(_msg: object) -> None:
        marks["cpu0"], marks["wall0"] = time.process_time(), time.perf_counter()
        link.remove_handler(first)

    link.add_handler(first)
    _, port = await link.open("127.0.0.1", 0)
    sender = subprocess.Popen(  # noqa: ASYNC220 - the sender is a separate process started once
        [
            sys.executable,
            __file__,
            "--send",
            str(port),
            "--vehicles",
            str(vehicles),
            "--messages",
            str(messages),
        ]
    )
    while sender.poll() is None:
        await asyncio.sleep(0.1)
    last = -1
    while link.stats.rx_messages != last:  # the backlog read to its end (idle waiting costs ~no CPU)
        last = link.stats.rx_messages
        marks["cpu1"], marks["wall1"], marks["n"] = time.process_time(), time.perf_counter(), last
        await asyncio.sleep(0.5)
    link.close()
    tlog.close()
    if "cpu0" not in marks or marks["n"] < 2:
        return {"messages": link.stats.rx_messages, "error": "nothing arrived"}
    got = marks["n"] - 1  # the CPU from the first message's end to the last one's end
    return {
        "messages": link.stats.rx_messages,
        "sent": messages,
        "us_per_message": 1e6 * (marks["cpu1"] - marks["cpu0"]) / got,
        "wall_s": marks["wall1"] - marks["wall0"],
        "dropped_bad": link.stats.dropped_bad,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trees", nargs="+", type=Path, default=[Path(__file__).resolve().parents[1]])
    ap.add_argument("--messages", type=int, default=40_000)
    ap.add_argument("--vehicles", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--send", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--receive", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.send:
        send(args.send, args.vehicles, args.messages)
        return 0
    if args.receive:
        print(json.dumps(asyncio.run(receive(args.vehicles, args.messages))))
        return 0
    results: dict[str, list[float]] = {str(t): [] for t in args.trees}
    for _ in range(args.rounds):
        for tree in args.trees:
            env = dict(os.environ, PYTHONPATH=str(tree))
            out = subprocess.run(
                [
                    sys.executable,
                    __file__,
                    "--receive",
                    "--vehicles",
                    str(args.vehicles),
                    "--messages",
                    str(args.messages),
                ],
                env=env,
                capture_output=True,
                text=True,
                check=False,
            )
            try:
                r = json.loads(out.stdout.strip().splitlines()[-1])
            except (IndexError, json.JSONDecodeError):
                print(f"{tree}: failed\n{out.stderr[-2000:]}", file=sys.stderr)
                continue
            print(f"{tree}: {r}", file=sys.stderr)
            if "us_per_message" in r:
                results[str(tree)].append(r["us_per_message"])
    print(
        f"receive path, {args.vehicles} vehicles, {args.messages} messages, CPU us per message "
        f"(median of {args.rounds} rounds, alternating):"
    )
    base = None
    for tree, xs in results.items():
        if not xs:
            print(f"  {tree}: no result")
            continue
        med = statistics.median(xs)
        base = base or med
        print(
            f"  {tree}: {med:.1f} us  (rounds: {', '.join(f'{x:.1f}' for x in xs)})  x{base / med:.2f} vs first"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
