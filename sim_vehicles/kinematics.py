"""A multirotor's translational motion, as a pure function ``step(state, goal, limits, dt)``.

Why so simple: the planner cares where a vehicle is and how long it takes to get somewhere, not
about rotor dynamics.  What matters for realism is that a vehicle cannot teleport: horizontal and
vertical speeds and accelerations are limited (PX4's MPC_* parameters), it brakes so as to stop on
its goal instead of overshooting, and it yaws at a limited rate.

Frame: local ENU (x east, y north, z up), metres, seconds, yaw in radians anti-clockwise from
east (the caller converts to MAVLink's NED heading).  Horizontal and vertical axes are controlled
separately, each either to a position or at a velocity, like PX4's position controller fed by a
SET_POSITION_TARGET_* type_mask.  Nothing here knows about time, sockets or modes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

GRAVITY = 9.80665


@dataclass(frozen=True)
class Limits:
    """Speed and acceleration limits (all > 0)."""

    speed_xy: float
    speed_up: float
    speed_down: float
    accel_xy: float
    accel_z: float
    yaw_rate: float  # rad/s


@dataclass(frozen=True)
class KinState:
    """Position (m), velocity (m/s), yaw (rad) and the last horizontal acceleration (for attitude)."""

    pos: np.ndarray  # (3,) x, y, z
    vel: np.ndarray  # (3,)
    yaw: float = 0.0
    accel: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @staticmethod
    def at(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> KinState:
        return KinState(np.array([x, y, z], float), np.zeros(3), yaw, np.zeros(3))


@dataclass(frozen=True)
class Goal:
    """What to track: per axis group a position, else a velocity, else stop (hold speed zero).

    ``pos_xy``/``vel_xy`` are (2,) arrays or None; ``pos_z``/``vel_z`` floats or None;
    ``yaw`` a heading to turn to, ``yaw_rate`` a rate to turn at (None: keep yaw);
    ``speed_xy`` optionally lowers the horizontal speed limit (e.g. a landing approach).
    """

    pos_xy: np.ndarray | None = None
    vel_xy: np.ndarray | None = None
    pos_z: float | None = None
    vel_z: float | None = None
    yaw: float | None = None
    yaw_rate: float | None = None
    speed_xy: float | None = None


BRAKE_MARGIN = 0.9  # plan braking a little below the acceleration limit, so the limit can always follow


def _approach_speed(distance: float, vmax: float, accel: float, dt: float) -> float:
    """Largest speed from which the vehicle can still stop at ``distance`` (and no faster than vmax).

    The discrete braking curve: slowing by a dt per step of dt, stopping from v = n a dt covers
    a dt^2 n (n + 1) / 2, so n = (sqrt(1 + 8 d / (a dt^2)) - 1) / 2.  Unlike the continuous
    sqrt(2 a d), the steps can follow it exactly, and the distance/dt cap makes the last step land
    on the goal instead of past it.
    """
    a = BRAKE_MARGIN * accel
    n = (math.sqrt(1.0 + 8.0 * distance / (a * dt * dt)) - 1.0) / 2.0
    return min(vmax, n * a * dt, distance / dt)


def _limit_accel(v_now: np.ndarray, v_want: np.ndarray, accel: float, dt: float) -> np.ndarray:
    dv = v_want - v_now
    norm = float(np.linalg.norm(dv))
    if norm > accel * dt:
        dv = dv * (accel * dt / norm)
    return v_now + dv


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def step(state: KinState, goal: Goal, limits: Limits, dt: float) -> KinState:
    """Advance ``state`` by ``dt`` seconds towards ``goal`` within ``limits``."""
    if dt <= 0:
        return state
    pos, vel = state.pos, state.vel
    vmax_xy = limits.speed_xy if goal.speed_xy is None else min(limits.speed_xy, goal.speed_xy)

    # horizontal: desired velocity towards the goal position, or the commanded velocity, or stop
    if goal.pos_xy is not None:
        delta = np.asarray(goal.pos_xy, float) - pos[:2]
        dist = float(np.linalg.norm(delta))
        want_xy = (
            np.zeros(2) if dist < 1e-9 else delta / dist * _approach_speed(dist, vmax_xy, limits.accel_xy, dt)
        )
    elif goal.vel_xy is not None:
        want_xy = np.asarray(goal.vel_xy, float)
        speed = float(np.linalg.norm(want_xy))
        if speed > vmax_xy:
            want_xy = want_xy * (vmax_xy / speed)
    else:
        want_xy = np.zeros(2)
    new_vxy = _limit_accel(vel[:2], want_xy, limits.accel_xy, dt)

    # vertical: same, with separate up/down limits
    if goal.pos_z is not None:
        dz = goal.pos_z - pos[2]
        vmax = limits.speed_up if dz > 0 else limits.speed_down
        want_z = math.copysign(_approach_speed(abs(dz), vmax, limits.accel_z, dt), dz)
    elif goal.vel_z is not None:
        want_z = min(max(goal.vel_z, -limits.speed_down), limits.speed_up)
    else:
        want_z = 0.0
    new_vz = float(_limit_accel(vel[2:], np.array([want_z]), limits.accel_z, dt)[0])

    new_vel = np.array([new_vxy[0], new_vxy[1], new_vz])
    new_pos = pos + new_vel * dt  # semi-implicit Euler: the distance/dt cap then cannot overshoot
    if new_pos[2] < 0.0:  # the ground stops a descent
        new_pos[2] = 0.0
        new_vel[2] = max(new_vel[2], 0.0)

    # yaw: turn towards the heading, or at the rate, never faster than the limit
    yaw = state.yaw
    if goal.yaw is not None:
        err = _wrap(goal.yaw - yaw)
        yaw = _wrap(yaw + max(-limits.yaw_rate * dt, min(limits.yaw_rate * dt, err)))
    elif goal.yaw_rate is not None:
        rate = max(-limits.yaw_rate, min(limits.yaw_rate, goal.yaw_rate))
        yaw = _wrap(yaw + rate * dt)
    return replace(state, pos=new_pos, vel=new_vel, yaw=yaw, accel=(new_vel - vel) / dt)


def attitude(state: KinState) -> tuple[float, float]:
    """Roll and pitch (rad) a multirotor would hold to produce its horizontal acceleration.

    Body x points along the yaw heading; pitching nose-down (negative pitch) accelerates forward,
    rolling right (positive roll) accelerates to the right, as in MAVLink's ATTITUDE.
    """
    ax, ay = float(state.accel[0]), float(state.accel[1])
    c, s = math.cos(state.yaw), math.sin(state.yaw)
    forward = c * ax + s * ay
    left = -s * ax + c * ay
    pitch = -math.atan2(forward, GRAVITY)
    roll = math.atan2(-left, GRAVITY)
    return roll, pitch
