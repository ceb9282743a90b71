"""End to end, whatever goes wrong: real ``gcs serve``, real ``sim_vehicles
spawn`` processes on loopback, and faults injected from outside:

* a vehicle frozen mid-move: its emulator process stopped with SIGSTOP for 5 s, then SIGCONT;
* a vehicle pushed above the ceiling (a relay replaces the GCS's setpoints with its own);
* a vehicle switched to HOLD by its own failsafe (the relay drops the GCS's setpoints to it);
* a NaN detection (and NaN / out-of-range telemetry) injected from a vehicle's own address.

In each the mission completes or ends safely, every vehicle is down at the end, and the minimum
3-D separation from the emulator's ground truth stays >= ``separation_m`` minus a position error:
``TRUTH_ERROR_M`` = 0.5 m.  Why 0.5 m: the layer keeps *legs* ``separation_m`` apart, but a real
multirotor does not fly exactly along its leg: the emulator's PX4-like position controller rounds
corners within its acceleration limits (8 m/s^2 here), and a vehicle that is braked or whose
autopilot takes over leaves its leg for up to one safety tick (<= 50 ms wall = 0.5 s simulated at
x10, at the 3 m/s vertical limit 1.5 m in the worst case, typically far less: the measured
minimum in these runs is printed by the tests).  For the frozen vehicle, which lives in a second
emulator process, the cross-process separation is a conservative bound (see
:func:`cross_min_separation`).
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from safety_relay import Relay
from serve_harness import DEMO, fleet, gcs_serve, min_separation, read_truth
from waiting import wait_until

from gcs.config import load_config
from vehicles.mavlink.link import open_dialect

pytestmark = pytest.mark.e2e

CFG = load_config(DEMO)
SEP = CFG.gcs.separation_m
TRUTH_ERROR_M = 0.5
STEPS = "5"
SPEEDUP = "10"


def _summary(d: Path) -> dict:
    return json.loads((d / "summary.json").read_text())


def _all_down(ticks: list[dict]) -> bool:
    return all(v["pos"][2] < 0.05 and not v["armed"] for v in ticks[-1]["vehicles"])


def _relay_config(tmp: Path, emulator_ceiling: float | None = None) -> Path:
    text = DEMO.read_text()
    if emulator_ceiling is not None:  # the vehicles' own fence higher than the GCS's ceiling
        text = text.replace("ceiling = 120.0\n\n[gcs]", f"ceiling = {emulator_ceiling}\n\n[gcs]")
        assert f"ceiling = {emulator_ceiling}" in text
        # ... and the policy the GCS gives them before take-off keeps it (else it sets theirs to its own)
        text = text.replace(
            "[gcs.failsafe]", f"[gcs.failsafe]\nceiling_margin_m = {emulator_ceiling - 120.0}", 1
        )
    p = tmp / "demo.toml"
    p.write_text(text)
    return p


def _fly_through_relay(
    tmp: Path, fault, config: Path, *gcs_args: str, steps: str = STEPS
) -> tuple[int, object, list[dict]]:
    """One mission through the relay; ``fault(gcs, relay)`` runs mid-mission."""
    relay = Relay()
    try:
        with gcs_serve(tmp, "--steps", steps, *gcs_args, config=config) as gcs:
            relay.start(gcs.port)
            with fleet(
                "--count",
                "3",
                "--speedup",
                SPEEDUP,
                "--out",
                f"127.0.0.1:{relay.port}",
                "--truth-log",
                str(tmp / "truth.jsonl"),
                config=config,
            ):
                gcs.wait_for_record("step", 1, timeout=90)
                fault(gcs, relay)
                code = gcs.wait(timeout=180)
    finally:
        relay.close()
    _, ticks = read_truth(tmp / "truth.jsonl")
    return code, gcs, ticks


# ------------------------------------------------------------------------------ HOLD by failsafe


def _hold_after(gcs, since: float) -> list[dict]:
    """Those of :func:`_held_after` that its failsafe's HOLD made (not a stall of its move before it)."""
    return [r for r in _held_after(gcs, since) if "hold" in r["reason"]]


def _held_after(gcs, since: float) -> list[dict]:
    """Sysid 2's "left" records from ``since`` (wall time) on: what the fault did, not what came before it.

    (On a loaded machine a vehicle may already have left and rejoined before the fault -- e.g. all
    three "stalled" at the start after a stall of the GCS itself -- and that is not the failsafe.)"""
    return [r for r in gcs.records("left") if r["sysid"] == 2 and r["wall"] >= since]


def _back_in_plan(gcs, since: float) -> float | None:
    """The wall time sysid 2 last rejoined the plan since ``since``, if no "left" came after it."""
    rejoins = [r["wall"] for r in gcs.records("rejoined") if r["sysid"] == 2 and r["wall"] >= since]
    lefts = [r["wall"] for r in _held_after(gcs, since)]
    if rejoins and (not lefts or rejoins[-1] > lefts[-1]):
        return rejoins[-1]
    return None


def test_vehicle_switched_to_hold_by_its_failsafe_leaves_the_plan_and_everyone_lands(tmp_path):
    began: list[float] = []

    def fault(gcs, relay: Relay) -> None:
        began.append(time.time())  # the records' wall clock
        relay.drop_setpoints.add(2)  # its offboard-loss failsafe (COM_OF_LOSS_T) puts it in HOLD
        left = wait_until(lambda: _hold_after(gcs, began[0]), "sysid 2 to leave the plan by HOLD", 60)
        relay.drop_setpoints.discard(2)  # the GCS's stream is back: it must not take the vehicle back
        n = len(gcs.records("step"))
        gcs.wait_for_record("step", n + 2, timeout=90)  # the others plan on without it...
        assert _hold_after(gcs, began[0]) == left  # (and it did not come back and leave)
        gcs.proc.send_signal(signal.SIGINT)  # ...until the operator ends the mission: everyone lands

    # Many steps, ended by SIGINT: with a fixed few, the mission could end (steps that keep their nodes
    # last 0.1 s) before the failsafe's 30 vehicle seconds, and a vehicle that holds during the landing
    # is not "left the plan by HOLD".
    code, gcs, ticks = _fly_through_relay(tmp_path, fault, _relay_config(tmp_path), steps="200")
    left = _hold_after(gcs, began[0])
    assert left, _held_after(gcs, began[0])
    assert not [
        r for r in gcs.records("rejoined") if r["sysid"] == 2 and r["wall"] > left[0]["wall"]
    ]  # no retake
    after = [r for r in gcs.records("step") if r["wall"] > left[0]["wall"]]
    assert after and all(2 not in r["sysids"] for r in after)  # the others carried on without it
    assert code == 0, gcs.stdout[-2000:] + gcs.stderr[-2000:]
    assert _all_down(ticks)
    worst = min_separation(ticks)
    print(f"HOLD failsafe: min 3-D separation from ground truth {worst:.2f} m")
    assert worst >= SEP - TRUTH_ERROR_M
    assert "Traceback" not in gcs.stderr


def test_vehicle_held_by_its_failsafe_is_taken_back_when_the_operator_allows_it(tmp_path):
    """``retake_control = true``: the held vehicle rejoins at a step boundary and stays in the plan.

    The GCS streams its hold point, asks for offboard again and gives the autopilot a grace to answer;
    the mode check of the very tick that starts the stream must not drop it again (it once did: the
    grace was set after that tick, so each rejoin was followed at once by "left: autopilot mode hold").
    """
    config = _relay_config(tmp_path)
    config.write_text(config.read_text().replace("[gcs]\n", "[gcs]\nretake_control = true\n", 1))

    began: list[float] = []
    lifted: list[float] = []
    back: list[float] = []

    def settled_back(gcs) -> float | None:
        """When sysid 2 last rejoined, if it is in the plan now and two steps since the lift had it."""
        rejoined = _back_in_plan(gcs, began[0])
        if rejoined is None:
            return None
        since = max(rejoined, lifted[0])
        with_it = [r for r in gcs.records("step") if r["wall"] > since and 2 in r["sysids"]]
        return rejoined if len(with_it) >= 2 else None

    def fault(gcs, relay: Relay) -> None:
        began.append(time.time())
        relay.drop_setpoints.add(2)
        wait_until(lambda: _hold_after(gcs, began[0]), "sysid 2 to leave the plan by HOLD", 60)
        relay.drop_setpoints.discard(2)
        lifted.append(time.time())
        # (its retake may come before the lift -- the GCS retries at once -- or after it: either way it must
        # end in the plan, flying steps with the others)
        back.append(wait_until(lambda: settled_back(gcs), "sysid 2 back in the plan for two steps", 90))
        gcs.proc.send_signal(signal.SIGINT)

    code, gcs, ticks = _fly_through_relay(tmp_path, fault, config, steps="200")
    left = _held_after(gcs, began[0])
    held = [r for r in left if "hold" in r["reason"]]
    # left by its failsafe while its setpoints were cut (before it, on a loaded machine, its move may have
    # dropped it as stalled: without setpoints it did not fly on; and a retake tried while they were still
    # cut is denied by its autopilot -- "no setpoint stream" -- and it holds again) -- and never again once
    # taken back after the fault
    assert held and held[0]["wall"] <= lifted[0], (left, lifted)
    assert all("hold" in r["reason"] or r["reason"].startswith("stalled") for r in left), left
    back_at = back[0]
    assert not [r for r in left if r["wall"] > back_at], left
    later = [r for r in gcs.records("step") if r["wall"] > back_at]
    assert later and all(2 in r["sysids"] for r in later), [r["sysids"] for r in later]
    modes = [v["mode"] for r in ticks if r["wall"] > back_at for v in r["vehicles"] if v["sysid"] == 2]
    assert "OFFBOARD" in modes  # its autopilot followed us again
    assert code == 0, gcs.stdout[-2000:] + gcs.stderr[-2000:]
    assert _all_down(ticks)
    assert min_separation(ticks) >= SEP - TRUTH_ERROR_M
    assert "Traceback" not in gcs.stderr


# ------------------------------------------------------------------------------ above the ceiling


def test_vehicle_pushed_above_the_ceiling_is_brought_back_in_its_column(tmp_path):
    ceiling = CFG.gcs.ceiling_m
    d = open_dialect()

    def fault(gcs, relay: Relay) -> None:
        relay.drop_setpoints.add(2)
        relay.wait_for(2)
        g = relay.position[2]

        def above() -> bool:
            relay.to_vehicle(
                2,
                d.MAVLink_set_position_target_global_int_message(
                    0, 2, 1, 6, 0x0FF8, g.lat, g.lon, ceiling + 20.0, 0, 0, 0, 0, 0, 0, 0, 0
                ),
            )
            return relay.position[2].relative_alt / 1000.0 > ceiling + 5.0

        wait_until(above, f"sysid 2 above {ceiling + 5} m", 60)
        relay.drop_setpoints.discard(2)

    code, gcs, ticks = _fly_through_relay(
        tmp_path, fault, _relay_config(tmp_path, emulator_ceiling=200.0), "--frame", "global"
    )
    peak = max(v["pos"][2] for r in ticks for v in r["vehicles"] if v["sysid"] == 2)
    assert peak > ceiling + 5.0  # it really was above the ceiling
    assert code in (0, 3, 6), gcs.stdout[-2000:]
    assert _all_down(ticks), gcs.stdout[-2000:]
    worst = min_separation(ticks)
    print(f"above the ceiling: peak {peak:.1f} m, min 3-D separation from ground truth {worst:.2f} m")
    assert worst >= SEP - TRUTH_ERROR_M
    # the GCS never commanded anyone above its ceiling (global frame: alt is above home)
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tmp_path / "mission.tlog"), dialect="common", notimestamps=False)
    highest = -math.inf
    while (m := log.recv_match(type="SET_POSITION_TARGET_GLOBAL_INT")) is not None:
        if m.get_srcSystem() == CFG.gcs.sysid:
            highest = max(highest, m.alt)
    frozen = [r for r in gcs.records("safety_hold") if "freezes" in json.dumps(r["reasons"])]
    assert highest <= ceiling + 0.01 or frozen, highest  # above it only to freeze where it was
    assert "Traceback" not in gcs.stderr


# ------------------------------------------------------------------------------ NaN from a vehicle


def test_nan_detection_and_telemetry_from_a_vehicles_own_address_are_dropped_and_counted(tmp_path):
    d = open_dialect()

    def fault(gcs, relay: Relay) -> None:
        relay.wait_for(1)
        for k in range(5):  # five distinct frames of each (an identical copy would be dropped as a duplicate)
            relay.as_vehicle(
                1,
                d.MAVLink_target_relative_message(
                    k, 0, 2, float("nan"), 1.0, 0.0, [1.0, 1.0, 1.0], 0.0, [1, 0, 0, 0], [1, 0, 0, 0], 0
                ),
            )
            relay.as_vehicle(
                1,
                d.MAVLink_home_position_message(
                    473977420, 85455940, 488000, float("nan"), 0.0, float(k), [1, 0, 0, 0], 0.0, 0.0, 0.0
                ),
            )
            relay.as_vehicle(
                1,
                d.MAVLink_global_position_int_message(k, 2_000_000_000, 85455940, 500000, 10000, 0, 0, 0, 0),
            )
        wait_until(lambda: len(gcs.records("step")) >= 2, "a second step after the injection", 90)

    code, gcs, ticks = _fly_through_relay(tmp_path, fault, _relay_config(tmp_path))
    assert code == 0, gcs.stdout[-2000:] + gcs.stderr[-3000:]
    dropped = _summary(tmp_path)["inbound_dropped"]
    assert dropped.get("TARGET_RELATIVE.x", 0) >= 5, dropped
    assert dropped.get("HOME_POSITION.x", 0) >= 5, dropped
    assert dropped.get("GLOBAL_POSITION_INT.lat", 0) >= 5, dropped
    assert len(gcs.records("step")) == int(STEPS)
    for r in gcs.records("step"):  # nothing non-finite reached the records
        assert "NaN" not in json.dumps(r)
    assert _all_down(ticks)
    assert min_separation(ticks) >= SEP - TRUTH_ERROR_M
    assert "Traceback" not in gcs.stderr


# ------------------------------------------------------------------------------ SIGSTOP mid-move


def _series(path: Path) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The wall time each truth tick was written, and each vehicle's positions at those ticks."""
    _, ticks = read_truth(path)
    t = np.array([r["wall"] for r in ticks])
    pos: dict[int, list] = {}
    for r in ticks:
        for v in r["vehicles"]:
            pos.setdefault(v["sysid"], []).append(v["pos"])
    return t, {s: np.array(p) for s, p in pos.items()}


def cross_min_separation(a: Path, b: Path, slack: float = 0.1) -> float:
    """A lower bound of the 3-D separation between the vehicles of two emulator processes.

    Each process logs its own ticks with the wall time it wrote them.  A vehicle of ``b`` stands at
    its tick ``k``'s position from that tick's wall time until its next tick's (all of a freeze, when
    the process was stopped in between; simulated time dilates after it, it does not skip), within
    ``slack``; it is compared with every tick of ``a`` (airborne vehicles only) in that interval: the
    minimum over these pairs can only be smaller than the true minimum, whatever the machine's load did
    to either process's pace.
    """
    ta, pa = _series(a)
    tb, pb = _series(b)
    lo = tb - slack
    hi = np.append(tb[1:], tb[-1]) + slack
    best = math.inf
    order = np.argsort(ta)
    ta = ta[order]
    for qb in pb.values():
        for qa in pa.values():
            qa = qa[order]
            for k in range(len(tb)):
                if qb[k, 2] <= 0.5:
                    continue
                i0, i1 = np.searchsorted(ta, lo[k]), np.searchsorted(ta, hi[k], side="right")
                seg = qa[i0:i1]
                seg = seg[seg[:, 2] > 0.5]
                if len(seg):
                    best = min(best, float(np.linalg.norm(seg - qb[k], axis=1).min()))
    return best


def test_vehicle_frozen_mid_move_by_sigstop_for_5_s(tmp_path):
    other = tmp_path / "other.toml"  # same world, vehicle 3 starts 10 m further east
    other.write_text(DEMO.read_text().replace("[emulator]\n", "[emulator]\nspawn_x = 195.0\n"))
    # The first move (take-off layers to the first plan's nodes, seconds long) is frozen: once the planner
    # keeps its nodes a step lasts 0.1 s at x10, so the mission is long and ended by SIGINT once the frozen
    # vehicle has left the plan and the others flew on, whatever the machine's load did to the timing.
    with gcs_serve(tmp_path, "--steps", "400") as gcs:
        out = f"127.0.0.1:{gcs.port}"
        with fleet(
            "--count", "2", "--speedup", SPEEDUP, "--out", out, "--truth-log", str(tmp_path / "a.jsonl")
        ):
            with fleet(
                "--count",
                "1",
                "--sysid-start",
                "3",
                "--speedup",
                SPEEDUP,
                "--out",
                out,
                "--truth-log",
                str(tmp_path / "b.jsonl"),
                config=other,
            ) as victim:
                gcs.wait_for_record(
                    "latency", 1, timeout=90
                )  # the first plan's setpoints are out: the move is on
                os.kill(victim.proc.pid, signal.SIGSTOP)
                try:
                    freeze_until = time.monotonic() + 5.0  # the fault: 5 s frozen (not a synchronisation)
                    wait_until(lambda: time.monotonic() >= freeze_until, "the 5 s freeze", 10)
                finally:
                    os.kill(victim.proc.pid, signal.SIGCONT)
                wait_until(
                    lambda: any(r["sysid"] == 3 for r in gcs.records("left")), "sysid 3 to leave the plan", 60
                )
                n = len(gcs.records("step"))
                gcs.wait_for_record("step", n + 2, timeout=120)  # the others fly on
                gcs.proc.send_signal(signal.SIGINT)
                code = gcs.wait(timeout=180)
    left = [r for r in gcs.records("left") if r["sysid"] == 3]
    assert left, gcs.records("left")  # it left the plan while frozen
    assert code in (0, 6), gcs.stdout[-2000:] + gcs.stderr[-2000:]
    _, ticks_a = read_truth(tmp_path / "a.jsonl")
    _, ticks_b = read_truth(tmp_path / "b.jsonl")
    assert _all_down(ticks_a) and _all_down(ticks_b), gcs.stdout[-2000:]
    inside = min_separation(ticks_a)
    across = cross_min_separation(tmp_path / "a.jsonl", tmp_path / "b.jsonl")
    print(f"SIGSTOP: min 3-D separation 1-2 {inside:.2f} m, with 3 (conservative) {across:.2f} m")
    assert inside >= SEP - TRUTH_ERROR_M
    assert across >= SEP - TRUTH_ERROR_M
    assert "Traceback" not in gcs.stderr
