"""Closest distances between straight-line legs, compiled (numba) pair by pair.

Why segments and not points: a vehicle flies from where it *is* to where it is commanded, and we
do not know how fast each one goes. Two legs whose closest points are ``separation_m`` apart are
safe whatever the speeds and whatever the timing; two points that are far apart say nothing about
the paths between them (the straight-line swap of ``tests/unit/test_serve_safety.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

EPS = 1e-12


@numba.njit(cache=True, inline="always")
def _pair(
    p1x: float,
    p1y: float,
    p1z: float,
    q1x: float,
    q1y: float,
    q1z: float,
    p2x: float,
    p2y: float,
    p2z: float,
    q2x: float,
    q2y: float,
    q2z: float,
) -> float:
    """Smallest distance between segments p1-q1 and p2-q2, one pair, in scalars.

    Ericson, *Real-Time Collision Detection*, 5.1.9, with the degenerate cases (a hovering vehicle's
    leg is a point) as branches.  Scalars, not (3,) arrays: the safety layer asks for a few pairs
    at a time many times a tick, where numpy's per-call overhead was most of the cost.
    """
    d1x, d1y, d1z = q1x - p1x, q1y - p1y, q1z - p1z
    d2x, d2y, d2z = q2x - p2x, q2y - p2y, q2z - p2z
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if a <= EPS and e <= EPS:  # both points
        s = 0.0
        t = 0.0
    elif a <= EPS:  # the first a point
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= EPS:  # the second a point
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > EPS * max(a * e, EPS) else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    dx = (p1x + d1x * s) - (p2x + d2x * t)
    dy = (p1y + d1y * s) - (p2y + d2y * t)
    dz = (p1z + d1z * s) - (p2z + d2z * t)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True)
def _rows(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distances of the pairs of rows (m, 3) x 4."""
    out = np.empty(len(p1))
    for k in range(len(p1)):
        out[k] = _pair(
            p1[k, 0],
            p1[k, 1],
            p1[k, 2],
            q1[k, 0],
            q1[k, 1],
            q1[k, 2],
            p2[k, 0],
            p2[k, 1],
            p2[k, 2],
            q2[k, 0],
            q2[k, 1],
            q2[k, 2],
        )
    return out


@numba.njit(cache=True)
def _all_pairs(s: np.ndarray, e: np.ndarray) -> np.ndarray:
    """(n, n) distances between the legs s[i] -> e[i]; inf on the diagonal."""
    n = len(s)
    out = np.empty((n, n))
    for i in range(n):
        out[i, i] = np.inf
        for j in range(i + 1, n):
            d = _pair(
                s[i, 0],
                s[i, 1],
                s[i, 2],
                e[i, 0],
                e[i, 1],
                e[i, 2],
                s[j, 0],
                s[j, 1],
                s[j, 2],
                e[j, 0],
                e[j, 1],
                e[j, 2],
            )
            out[i, j] = d
            out[j, i] = d
    return out


@numba.njit(cache=True)
def _close_pairs(s: np.ndarray, e: np.ndarray, within: float) -> np.ndarray:
    """(n, n) bool: legs closer than ``within``; a bounding-box test before each exact distance."""
    n = len(s)
    out = np.zeros((n, n), dtype=np.bool_)
    lo = np.minimum(s, e)
    hi = np.maximum(s, e)
    for i in range(n):
        for j in range(i + 1, n):
            apart = False
            for ax in range(3):
                if lo[i, ax] - within > hi[j, ax] or hi[i, ax] + within < lo[j, ax]:
                    apart = True
                    break
            if apart:
                continue
            d = _pair(
                s[i, 0],
                s[i, 1],
                s[i, 2],
                e[i, 0],
                e[i, 1],
                e[i, 2],
                s[j, 0],
                s[j, 1],
                s[j, 2],
                e[j, 0],
                e[j, 1],
                e[j, 2],
            )
            if d < within:
                out[i, j] = True
                out[j, i] = True
    return out


@numba.njit(cache=True)
def _to_obstacles(s: np.ndarray, e: np.ndarray, o: np.ndarray) -> np.ndarray:
    """(n, k) distances between the legs s[i] -> e[i] and the segments o[j] (k, 2, 3)."""
    n, k = len(s), len(o)
    out = np.empty((n, k))
    for i in range(n):
        for j in range(k):
            out[i, j] = _pair(
                s[i, 0],
                s[i, 1],
                s[i, 2],
                e[i, 0],
                e[i, 1],
                e[i, 2],
                o[j, 0, 0],
                o[j, 0, 1],
                o[j, 0, 2],
                o[j, 1, 0],
                o[j, 1, 1],
                o[j, 1, 2],
            )
    return out


def _rows3(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1, 3))


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Smallest distance between segments p1-q1 and p2-q2 (arrays (..., 3), broadcast)."""
    p1, q1, p2, q2 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (p1, q1, p2, q2)))
    shape = p1.shape[:-1]
    return _rows(_rows3(p1), _rows3(q1), _rows3(p2), _rows3(q2)).reshape(shape)


def leg_distances(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(n, n) smallest distances between the legs ``starts[i] -> ends[i]``; inf on the diagonal."""
    return _all_pairs(_rows3(starts), _rows3(ends))


def close_legs(starts: np.ndarray, ends: np.ndarray, within: float) -> np.ndarray:
    """(n, n) bool: legs ``starts[i] -> ends[i]`` closer than ``within`` (False on the diagonal).

    Exactly ``leg_distances(starts, ends) < within``, for hundreds of vehicles: two legs whose
    bounding boxes are more than ``within`` apart on some axis are farther apart than that, so only
    the pairs whose grown boxes overlap (a few per vehicle in a spread fleet) get the segment test.
    """
    return _close_pairs(_rows3(starts), _rows3(ends), float(within))


def obstacle_distances(starts: np.ndarray, ends: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """(n, k) smallest distances between the legs and k obstacle segments (k, 2, 3)."""
    o = np.ascontiguousarray(np.asarray(obstacles, dtype=float).reshape(-1, 2, 3))
    return _to_obstacles(_rows3(starts), _rows3(ends), o)


def column(position: np.ndarray, bottom: float, top: float) -> np.ndarray:
    """The vertical segment through ``position`` from ``bottom`` to ``top``: the obstacle a vehicle
    we no longer command may fly in (its autopilot descends, climbs to RTL altitude, or holds)."""
    p = np.asarray(position, dtype=float)
    return np.array([[p[0], p[1], min(bottom, p[2])], [p[0], p[1], max(top, p[2])]])


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel here before anything flies: the first safety tick
    would otherwise stall the event loop for seconds -- and the heartbeats with it, long enough for
    ArduCopter 4.0's fixed 5 s GCS failsafe at ``--speedup 5``."""
    p = np.zeros((2, 3))
    q = np.ones((2, 3))
    segment_distance(p[0], q[0], p[1], q[1])
    leg_distances(p, q)
    close_legs(p, q, 1.0)
    obstacle_distances(p, q, np.zeros((1, 2, 3)))
