"""Autopilot modes are facts: who flies a vehicle is what its HEARTBEAT says, not what we asked.

A vehicle in the plan whose autopilot leaves OFFBOARD/GUIDED without our command (its failsafe
put it in HOLD, an RC pilot took over) or reports RTL/LAND leaves the plan at once.  Whether the
GCS then takes it back is the operator's choice (``gcs.retake_control``, default no, as a careful
operator would).  Until it is down, the path its autopilot may fly is an obstacle for everyone
else's legs: a *column* through where it is -- LAND descends in it, RTL climbs in it first; a
vehicle in HOLD stays where it is.  Pure functions.
"""

from __future__ import annotations

import numpy as np

from gcs.safety.geometry import column

RTL_HEADROOM = 1.25


def leave_reason(following: bool, mode: str | None, retake: bool = False) -> str | None:
    """Why a vehicle in the plan must leave it now (None: it still follows our setpoints); without ``retake``
    the reason names the setting that would take it back."""
    if following:
        return None
    hint = "" if retake else "; taken back when it holds again only with [gcs] retake_control = true"
    return f"autopilot mode {mode or 'unknown'} (left offboard/guided without our command{hint})"


def obstacle(mode: str | None, position: np.ndarray, ceiling: float) -> np.ndarray:
    """The segment (2, 3) a vehicle we do not command may fly in, from its mode and measured position."""
    p = np.asarray(position, dtype=float)
    if mode == "hold":
        return np.array([p, p])
    if mode == "land":
        return column(p, 0.0, p[2])
    # rtl, unknown or anything else: the whole column, up to the autopilot's own fence (PX4's
    # GF_MAX_VER_DIST; 1.25 x our ceiling is the emulator's default), not only up to ours
    return column(p, 0.0, RTL_HEADROOM * max(ceiling, float(p[2])))
