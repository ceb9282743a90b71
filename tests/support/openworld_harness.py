"""Helpers of the open-world end-to-end tests: fly one demo mission, then read what happened from every side.

Built on :mod:`serve_harness` (real ``gcs serve`` and ``sim_vehicles spawn`` processes on loopback),
which it only uses.  :class:`Flight` gathers the GCS's exit status, its summary and mission log, its
own log (reboot warnings), and the emulator's ground truth, so each test asserts the issue's
done-when list on one flight.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Self

from serve_harness import DEMO, Gcs, fleet, gcs_serve, read_truth

from vehicles.clock import MIN_SPAN_S, WINDOW_S


@dataclass
class Flight:
    gcs: Gcs
    code: int
    log_dir: Path
    ticks: list[dict]

    @property
    def summary(self) -> dict:
        return json.loads((self.log_dir / "summary.json").read_text())

    @property
    def gcs_log(self) -> str:
        return (self.log_dir / "gcs.log").read_text()

    def explain(self) -> str:
        return f"exit {self.code}\n{self.gcs.stdout[-1500:]}\n{self.gcs.stderr[-3000:]}"

    def top_altitude(self) -> float:
        return max(v["pos"][2] for r in self.ticks for v in r["vehicles"])

    def top_before_offboard(self) -> dict[int, float]:
        """Each vehicle's highest altitude before it first followed the GCS's setpoints: its take-off."""
        top: dict[int, float] = {}
        done: set[int] = set()
        for r in self.ticks:
            for v in r["vehicles"]:
                if v["mode"] == "OFFBOARD":
                    done.add(v["sysid"])
                if v["sysid"] not in done:
                    top[v["sysid"]] = max(top.get(v["sysid"], 0.0), v["pos"][2])
        return top

    def all_down_and_disarmed(self) -> bool:
        return all(v["pos"][2] == 0.0 and not v["armed"] for v in self.ticks[-1]["vehicles"])


def fly_emulated(
    log_dir: Path,
    autopilot: str,
    speedup: float,
    steps: int,
    *gcs_args: str,
    timeout: float = 300.0,
    config: Path = DEMO,
) -> Flight:
    """The demo mission against ``sim_vehicles spawn --autopilot A --speedup K`` (3 vehicles)."""
    truth = log_dir / "truth.jsonl"
    with (
        gcs_serve(log_dir, "--steps", str(steps), *gcs_args, config=config) as gcs,
        fleet(
            "--count",
            "3",
            "--speedup",
            str(speedup),
            "--autopilot",
            autopilot,
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(truth),
            config=config,
        ),
    ):
        code = gcs.wait(timeout=timeout)
    _, ticks = read_truth(truth)
    return Flight(gcs, code, log_dir, ticks)


def emulator_speeds(
    ticks: list[dict], wall_end: float, span_s: float = WINDOW_S, piece_s: float = MIN_SPAN_S
) -> tuple[float, float, float]:
    """How fast the emulator's simulated time really ran over the ``span_s`` wall seconds before ``wall_end``:
    (slowest, overall, fastest), the extremes over pieces of ``piece_s`` wall seconds.

    Its ``--speedup`` is an upper bound: on a busy machine simulated time dilates (sim_vehicles/pacing.py),
    so the vehicles' clock -- the thing the GCS estimates -- runs slower than asked, and the truth log's
    (simulated t, wall) pairs say by how much.  When the load comes and goes, the speed varies inside the
    window, and the GCS's estimate (a median of slopes over it, vehicles/clock.py) may be anywhere between
    the slowest and the fastest piece -- not necessarily at the window's average.
    """
    window = [r for r in ticks if wall_end - span_s <= r["wall"] <= wall_end]
    assert len(window) >= 2 and window[-1]["wall"] > window[0]["wall"], f"no emulator ticks before {wall_end}"
    overall = (window[-1]["t"] - window[0]["t"]) / (window[-1]["wall"] - window[0]["wall"])
    pieces, start = [], window[0]
    for r in window[1:]:
        if r["wall"] - start["wall"] >= piece_s:
            pieces.append((r["t"] - start["t"]) / (r["wall"] - start["wall"]))
            start = r
    return (min(pieces), overall, max(pieces)) if pieces else (overall, overall, overall)


def assert_clean_flight(f: Flight, nominal_speed: float) -> None:
    """The issue's done-when for one flight: exit 0, no spurious reboot, clock within 10 %, all down.

    The clock is held against the speed the emulator really ran at over the estimator's window (at most
    ``nominal_speed``; less when the machine made it dilate), at the mission's start and at its end: within
    10 % of the slowest and the fastest stretch of it (one speed, on an idle machine).
    """
    assert f.code == 0, f.explain()
    s = f.summary
    assert s["reboots"] == {}, s["reboots"]
    assert "rebooted" not in f.gcs_log
    assert [r for r in f.gcs.records("link") if r["event"] == "rebooted"] == []
    start = f.gcs.records("vehicles")[0]
    end_wall = (f.log_dir / "summary.json").stat().st_mtime
    for scale, wall in ((start["clock_scale"], start["wall"]), (s["vehicle_clock"]["scale"], end_wall)):
        slowest, overall, fastest = emulator_speeds(f.ticks, wall)
        assert overall <= 1.02 * nominal_speed, (overall, nominal_speed)
        assert 0.9 * slowest <= scale <= 1.1 * fastest, (
            scale,
            (slowest, overall, fastest),
            nominal_speed,
            s["vehicle_clock"],
        )
    assert f.all_down_and_disarmed(), f.ticks[-1]["vehicles"]


MAVSDK_VEHICLE = Path(__file__).with_name("mavsdk_server_vehicle.py")


def fly_mavsdk(log_dir: Path, steps: int, *gcs_args: str, timeout: float = 400.0) -> Flight:
    """The demo mission against three MAVSDK-server test vehicles (real time), in their own process."""
    import signal
    import subprocess
    import sys

    from procs import read_until, stop_process
    from serve_harness import ENV

    truth = log_dir / "truth.jsonl"
    # MAVSDK's server plugins have no FENCE mission (docs/emulator/vehicle.md): these vehicles fly on the GCS's
    # own fence alone, which the operator must allow explicitly.
    config = log_dir / "mavsdk.toml"
    config.write_text(DEMO.read_text().replace("[gcs.failsafe]", '[gcs.failsafe]\nfence = "best_effort"', 1))
    with gcs_serve(log_dir, "--steps", str(steps), *gcs_args, config=config) as gcs:
        cmd = [
            sys.executable,
            str(MAVSDK_VEHICLE),
            "--count",
            "3",
            "--gcs",
            f"127.0.0.1:{gcs.port}",
            "--truth",
            str(truth),
        ]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=ENV)
        try:
            read_until(proc, "ready:", "the MAVSDK test vehicles to say they are ready", [], timeout=60)
            code = gcs.wait(timeout=timeout)
        finally:
            stop_process(proc, 20, signal.SIGINT)
    _, ticks = read_truth(truth)
    return Flight(gcs, code, log_dir, ticks)


class _UdpThread:
    """A MAVLink party of the test process: a real 127.0.0.1 UDP socket served by a thread of its own.

    ``with`` starts the thread; leaving the block stops it and closes the socket.  Subclasses write ``_run``.
    """

    def __init__(self, sysid: int, compid: int) -> None:
        import socket
        import threading

        from pymavlink.dialects.v20 import common as dialect

        self.d = dialect
        self.mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)
        self.sock.close()


class Rogue(_UdpThread):
    """Another sysid on the GCS's port whose clock runs 50x: HEARTBEAT and GLOBAL_POSITION_INT at 10 Hz.

    A real UDP socket on 127.0.0.1 in a thread of the test process; pymavlink packs the bytes.
    """

    def __init__(self, port: int, sysid: int = 77, rate: float = 50.0) -> None:
        super().__init__(sysid, 1)
        self.to = ("127.0.0.1", port)
        self.rate = rate
        self.sent = 0

    def _run(self) -> None:
        import time

        t0 = time.monotonic()
        i = 0
        while not self.stop.wait(0.1):  # the rogue's own send period, not synchronisation
            boot = 1 + int((time.monotonic() - t0) * self.rate * 1000)
            msgs = [
                self.d.MAVLink_global_position_int_message(
                    boot, 473977420, 85455940, 538000, 50000, 0, 0, 0, 0
                )
            ]
            if i % 10 == 0:
                msgs.append(self.d.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
            for m in msgs:
                self.sock.sendto(bytes(m.pack(self.mav)), self.to)
                self.mav.seq = (self.mav.seq + 1) % 256
                self.sent += 1
            i += 1


def fly_emulated_with_rogue(
    log_dir: Path, autopilot: str, speedup: float, steps: int, timeout: float = 300.0
) -> tuple[Flight, int]:
    truth = log_dir / "truth.jsonl"
    with gcs_serve(log_dir, "--steps", str(steps)) as gcs, Rogue(gcs.port) as rogue:
        with fleet(
            "--count",
            "3",
            "--speedup",
            str(speedup),
            "--autopilot",
            autopilot,
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(truth),
        ):
            code = gcs.wait(timeout=timeout)
        sent = rogue.sent
    _, ticks = read_truth(truth)
    return Flight(gcs, code, log_dir, ticks), sent


class Monitor(_UdpThread):
    """A QGroundControl stand-in on a real 127.0.0.1 UDP socket (a thread of the test process).

    It records what it hears; once it has heard sysid 1 it asks for one parameter (a read, which the
    GCS passes on) and tries to command (a HEARTBEAT as another GCS, a LAND mode, a disarm: all refused).
    """

    def __init__(self) -> None:
        super().__init__(254, 190)
        self.parser = self.d.MAVLink(None)
        self.parser.robust_parsing = True
        self.sock.settimeout(0.2)  # how often the thread looks at ``stop`` while nothing comes
        self.heard: dict[str, set[int]] = {}
        self.param_values: list[str] = []
        self.sent_commands = 0

    def _send(self, msg, to) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), to)
        self.mav.seq = (self.mav.seq + 1) % 256

    def _run(self) -> None:
        d = self.d
        gcs = None
        while not self.stop.is_set():
            try:
                data, gcs = self.sock.recvfrom(65536)
            except OSError:
                data = b""
            for m in self.parser.parse_buffer(data) or [] if data else []:
                t = m.get_type()
                self.heard.setdefault(t, set()).add(m.get_srcSystem())
                if t == "PARAM_VALUE":
                    self.param_values.append(m.param_id)
            if (
                gcs is not None
                and 1 in self.heard.get("HEARTBEAT", set())
                and not self.param_values
                and self.sent_commands < 200
            ):
                self._send(d.MAVLink_param_request_read_message(1, 1, b"MPC_XY_VEL_MAX", -1), gcs)
                self._send(d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), gcs)
                self._send(
                    d.MAVLink_command_long_message(1, 1, 176, 0, 1, 4, 6, 0, 0, 0, 0), gcs
                )  # AUTO.LAND
                self._send(
                    d.MAVLink_command_long_message(2, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0), gcs
                )  # force disarm
                self.sent_commands += 1


def fly_with_monitor(
    log_dir: Path, speedup: float, steps: int, timeout: float = 300.0
) -> tuple[Flight, Monitor]:
    truth = log_dir / "truth.jsonl"
    with (
        Monitor() as mon,
        gcs_serve(log_dir, "--steps", str(steps), "--forward", f"udp:127.0.0.1:{mon.port}") as gcs,
    ):
        with fleet(
            "--count",
            "3",
            "--speedup",
            str(speedup),
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(truth),
        ):
            code = gcs.wait(timeout=timeout)
    _, ticks = read_truth(truth)
    return Flight(gcs, code, log_dir, ticks), mon
