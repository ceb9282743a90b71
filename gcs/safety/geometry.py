"""Closest distances between straight-line legs, vectorised.

Why segments and not points: a vehicle flies from where it *is* to where it is commanded, and we
do not know how fast each one goes. Two legs whose closest points are ``separation_m`` apart are
safe whatever the speeds and whatever the timing; two points that are far apart say nothing about
the paths between them (the straight-line swap of ``tests/test_serve_safety.py``).
"""

from __future__ import annotations

import numpy as np

EPS = 1e-12


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Smallest distance between segments p1-q1 and p2-q2 (arrays (..., 3), broadcast).

    Ericson, *Real-Time Collision Detection*, 5.1.9, written with ``np.where`` so that degenerate
    segments (a hovering vehicle is a point) need no special case.
    """
    p1, q1, p2, q2 = (np.asarray(x, dtype=float) for x in (p1, q1, p2, q2))
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    a_ok, e_ok = a > EPS, e > EPS
    safe_a = np.where(a_ok, a, 1.0)
    safe_e = np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s_general = np.where(denom > EPS * np.maximum(a * e, EPS), (b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0)
    s = np.clip(s_general, 0.0, 1.0)
    t = (b * s + f) / safe_e
    s = np.where(t < 0.0, np.clip(-c / safe_a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / safe_a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate cases: first a point, second a point, or both
    s = np.where(~a_ok, 0.0, np.where(~e_ok, np.clip(-c / safe_a, 0.0, 1.0), s))
    t = np.where(~e_ok, 0.0, np.where(~a_ok, np.clip(f / safe_e, 0.0, 1.0), t))
    c1 = p1 + d1 * s[..., None]
    c2 = p2 + d2 * t[..., None]
    return np.linalg.norm(c1 - c2, axis=-1)


def leg_distances(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(n, n) smallest distances between the legs ``starts[i] -> ends[i]``; inf on the diagonal."""
    s = np.asarray(starts, dtype=float).reshape(-1, 3)
    e = np.asarray(ends, dtype=float).reshape(-1, 3)
    d = segment_distance(s[:, None, :], e[:, None, :], s[None, :, :], e[None, :, :])
    np.fill_diagonal(d, np.inf)
    return d


def close_legs(starts: np.ndarray, ends: np.ndarray, within: float) -> np.ndarray:
    """(n, n) bool: legs ``starts[i] -> ends[i]`` closer than ``within`` (False on the diagonal).

    Exactly ``leg_distances(starts, ends) < within``, for hundreds of vehicles: two legs whose
    bounding boxes are more than ``within`` apart on some axis are farther apart than that, so only
    the pairs whose grown boxes overlap (a few per vehicle in a spread fleet) get the segment test.
    """
    s = np.asarray(starts, dtype=float).reshape(-1, 3)
    e = np.asarray(ends, dtype=float).reshape(-1, 3)
    n = len(s)
    lo, hi = np.minimum(s, e), np.maximum(s, e)
    out = np.zeros((n, n), dtype=bool)
    if n < 2:
        return out
    grown_lo, grown_hi = lo - within, hi + within
    boxes = np.ones((n, n), dtype=bool)
    for ax in range(3):  # one axis at a time: (n, n) temporaries, not (n, n, 3)
        boxes &= (grown_lo[:, None, ax] <= hi[None, :, ax]) & (grown_hi[:, None, ax] >= lo[None, :, ax])
    ii, jj = np.nonzero(np.triu(boxes, 1))
    if len(ii):
        near = segment_distance(s[ii], e[ii], s[jj], e[jj]) < within
        out[ii[near], jj[near]] = True
        out[jj[near], ii[near]] = True
    return out


def obstacle_distances(starts: np.ndarray, ends: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """(n, k) smallest distances between the legs and k obstacle segments (k, 2, 3)."""
    s = np.asarray(starts, dtype=float).reshape(-1, 3)
    e = np.asarray(ends, dtype=float).reshape(-1, 3)
    o = np.asarray(obstacles, dtype=float).reshape(-1, 2, 3)
    if len(o) == 0:
        return np.full((len(s), 0), np.inf)
    return segment_distance(s[:, None, :], e[:, None, :], o[None, :, 0, :], o[None, :, 1, :])


def column(position: np.ndarray, bottom: float, top: float) -> np.ndarray:
    """The vertical segment through ``position`` from ``bottom`` to ``top``: the obstacle a vehicle
    we no longer command may fly in (its autopilot descends, climbs to RTL altitude, or holds)."""
    p = np.asarray(position, dtype=float)
    return np.array([[p[0], p[1], min(bottom, p[2])], [p[0], p[1], max(top, p[2])]])
