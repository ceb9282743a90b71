"""The emulator's tick schedule: simulated time dilates after a stall, it never skips (pure, no clock)."""

from __future__ import annotations

import pytest

from sim_vehicles.pacing import Pacer, SpeedWatch

pytestmark = pytest.mark.unit

DT, K = 0.05, 10.0  # 20 Hz world at --speedup 10: one tick every 5 ms of wall time
PERIOD = DT / K


def run(pacer: Pacer, wakes: list[float]) -> list[float]:
    """Start one tick at each wall time in ``wakes``; return the simulated time after each."""
    out = []
    for n, now in enumerate(wakes, start=1):
        pacer.start(n, now)
        out.append(n * pacer.dt)
    return out


def test_on_time_ticks_run_at_the_speedup():
    p = Pacer(K, DT, wall0=100.0)
    for n in range(1, 201):
        assert p.delay(n, 100.0 + (n - 1) * PERIOD) == pytest.approx(PERIOD)
        assert p.start(n, 100.0 + n * PERIOD) == 0.0
    assert p.dilations == 0
    assert p.effective_speed(200, 100.0 + 200 * PERIOD) == pytest.approx(K)


def test_jitter_within_one_period_is_caught_up():
    p = Pacer(K, DT, wall0=0.0)
    for n in range(1, 101):
        due = p.due(n)
        assert p.start(n, due + 0.9 * PERIOD) == 0.0  # every tick late by 90% of a period
    assert p.dilations == 0
    assert p.due(101) == pytest.approx(101 * PERIOD), "the schedule did not move: no drift"


def test_a_stall_advances_one_step_then_the_schedule_moves_on():
    p = Pacer(K, DT, wall0=0.0)
    for n in range(1, 11):
        p.start(n, n * PERIOD)
    stall = 0.3  # the machine stopped us for 0.3 s = 3 simulated seconds at K = 10
    woke = 10 * PERIOD + stall
    lost = p.start(11, woke)
    assert lost == pytest.approx(stall - PERIOD)  # tick 11 was due one period after tick 10
    assert p.dilations == 1
    # the next tick is due one period after this one, not at once: no burst of 60 catch-up ticks
    assert p.delay(12, woke) == pytest.approx(PERIOD)
    assert p.delay(13, woke) == pytest.approx(2 * PERIOD)
    # simulated time after the stall: 11 ticks, i.e. 0.55 s, although 0.35 s of wall time = 3.5 sim s passed
    assert p.effective_speed(11, woke) == pytest.approx(11 * DT / woke)
    assert p.effective_speed(11, woke) < K / 5
    assert p.dilated_wall_s == pytest.approx(stall - PERIOD)


def test_a_failsafe_timer_counts_only_simulated_steps_across_a_stall():
    """3 s offboard-loss timeout, setpoints every 50 ms of wall time, one 1 s stall of the whole machine."""
    p = Pacer(K, DT, wall0=0.0)
    wall, tick, last_setpoint, worst_gap = 0.0, 0, 0.0, 0.0
    while tick < 400:
        wall = max(wall, p.due(tick + 1))
        if 0.5 <= wall < 0.5 + PERIOD:
            wall += 1.0  # the stall: nothing runs, neither the client nor the emulator
        p.start(tick + 1, wall)
        tick += 1
        sim = tick * DT
        if int(wall / 0.05) != int((wall - PERIOD) / 0.05):  # the client's 20 Hz wall-clock stream
            worst_gap = max(worst_gap, sim - last_setpoint)
            last_setpoint = sim
    assert worst_gap < 3.0 * 0.5, f"a simulated gap of {worst_gap:.2f} s between setpoints"


def test_speed_watch_reports_a_slow_window_once_per_quiet_period():
    w = SpeedWatch(K, DT, wall0=0.0, window=5.0, threshold=0.9, quiet=30.0)
    assert w.check(500, 4.9) is None  # window not complete
    assert w.check(1000, 5.0) is None  # 1000 ticks x 0.05 s in 5 s = x10: on speed
    assert w.check(1500, 10.0) == pytest.approx(5.0)  # 25 simulated seconds in 5 s: x5, warned
    assert w.check(2000, 15.0) is None  # slow again, but within the quiet period
    assert w.slowest == pytest.approx(5.0)
    assert w.check(2500, 45.0) == pytest.approx(25.0 / 30.0)
