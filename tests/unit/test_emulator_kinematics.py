"""The pure multirotor kinematics: limits hold, goals are reached without overshoot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicles.kinematics import Goal, KinState, Limits, attitude, step

pytestmark = pytest.mark.unit

LIM = Limits(
    speed_xy=12.0, speed_up=3.0, speed_down=1.5, accel_xy=5.0, accel_z=4.0, yaw_rate=math.radians(45)
)


def fly(state, goal, seconds, dt=0.05, limits=LIM):
    trace = [state]
    for _ in range(int(round(seconds / dt))):
        state = step(state, goal, limits, dt)
        trace.append(state)
    return state, trace


@pytest.mark.parametrize("dt", [0.01, 0.05, 0.2])
def test_position_goal_reached_within_limits_no_overshoot(dt):
    goal = Goal(pos_xy=np.array([300.0, -400.0]), pos_z=50.0)
    end, trace = fly(KinState.at(0, 0, 0), goal, 120.0, dt)
    assert np.allclose(end.pos, [300, -400, 50], atol=1e-3) and np.allclose(end.vel, 0, atol=1e-3)
    speeds = np.array([np.linalg.norm(s.vel[:2]) for s in trace])
    assert speeds.max() <= LIM.speed_xy + 1e-9 and speeds.max() > 0.99 * LIM.speed_xy
    vz = np.array([s.vel[2] for s in trace])
    assert vz.max() <= LIM.speed_up + 1e-9
    acc = np.diff([s.vel for s in trace], axis=0) / dt
    assert np.linalg.norm(acc[:, :2], axis=1).max() <= LIM.accel_xy + 1e-6
    assert np.abs(acc[:, 2]).max() <= LIM.accel_z + 1e-6
    # distance to the goal never grows (no overshoot)
    dist = np.array([np.linalg.norm(s.pos[:2] - [300, -400]) for s in trace])
    assert np.all(np.diff(dist) <= 1e-9)
    assert max(s.pos[2] for s in trace) <= 50.0 + 1e-9


def test_travel_time_matches_the_speed_limit():
    _end, trace = fly(KinState.at(0, 0, 10), Goal(pos_xy=np.array([1200.0, 0.0]), pos_z=10.0), 110.0)
    t_arrive = next(i for i, s in enumerate(trace) if abs(s.pos[0] - 1200) < 0.5) * 0.05
    # 1200 m at 12 m/s is 100 s, plus the time lost accelerating and braking (v/a = 2.4 s)
    assert 100.0 < t_arrive < 104.0


def test_descent_is_slower_and_the_ground_stops_it():
    _, trace = fly(KinState.at(0, 0, 20), Goal(vel_z=-10.0), 30.0)
    assert min(s.vel[2] for s in trace) >= -LIM.speed_down - 1e-9
    assert trace[-1].pos[2] == 0.0 and trace[-1].vel[2] == 0.0


def test_velocity_goal_is_clamped_and_no_goal_brakes():
    s, _ = fly(KinState.at(0, 0, 10), Goal(vel_xy=np.array([30.0, 0.0]), pos_z=10.0), 10.0)
    assert s.vel[0] == pytest.approx(12.0) and s.vel[1] == pytest.approx(0.0)
    s, _ = fly(s, Goal(), 5.0)
    assert np.allclose(s.vel, 0.0)


def test_yaw_turns_at_the_rate_limit_the_short_way():
    s = KinState.at(0, 0, 10, yaw=math.radians(170))
    s1 = step(s, Goal(yaw=math.radians(-170)), LIM, 0.1)
    assert math.degrees(s1.yaw) == pytest.approx(174.5)  # +4.5 deg through 180, not -340
    s2, _ = fly(s, Goal(yaw=math.radians(-170)), 2.0)
    assert math.degrees(s2.yaw) == pytest.approx(-170.0)


def test_attitude_tilts_into_the_acceleration():
    s = step(KinState.at(0, 0, 10, yaw=0.0), Goal(vel_xy=np.array([10.0, 0.0])), LIM, 0.1)  # nose east
    roll, pitch = attitude(s)
    assert pitch < 0 and abs(roll) < 1e-9
    assert math.tan(-pitch) * 9.80665 == pytest.approx(LIM.accel_xy)


def test_zero_dt_is_identity():
    s = KinState.at(1, 2, 3)
    assert step(s, Goal(pos_z=10.0), LIM, 0.0) is s
