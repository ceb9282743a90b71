"""The moving targets (paper, Eq. 1-2): constant velocity with process noise, reflected at the border.

State of target j is (x, xdot, y, ydot).  One step of ``dt`` seconds is
``x' = Phi x + gamma`` with ``Phi`` the constant-velocity transition and ``gamma ~ N(0, q dt I4)``;
with ``dt = 1`` that is the paper's ``N(0, Q)``, Q = q I4.  Scaling the noise with ``dt`` lets the
emulator tick faster than the paper's unit step and still produce the same statistics per second.

The paper does not say what happens at the region's edge.  We reflect: a target that would leave
the region is mirrored back inside and the crossing velocity component changes sign, so B stays
constant (as the paper assumes) and the motion stays a constant-velocity model everywhere inside.

Everything here is pure: arrays and a ``numpy.random.Generator`` in, arrays out.  Arrays may carry
leading batch axes (independent runs side by side); the last axis is always the 4-vector state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

X, VX, Y, VY = 0, 1, 2, 3


@dataclass(frozen=True)
class TargetModel:
    count: int
    length: float
    width: float
    speed: float = 5.0
    heading_deg: float | None = None  # None: uniformly random heading per target
    process_noise: float = 0.1  # q: variance per second of each state component's noise


def initial_states(model: TargetModel, rng: np.random.Generator) -> np.ndarray:
    """B targets at uniform random positions, moving at ``speed`` in a random (or given) heading."""
    b = model.count
    pos = rng.uniform(size=(b, 2)) * np.array([model.length, model.width])
    if model.heading_deg is None:
        heading = rng.uniform(0.0, 2.0 * np.pi, size=b)
    else:
        heading = np.full(b, np.radians(model.heading_deg))
    state = np.empty((b, 4))
    state[:, X], state[:, Y] = pos[:, 0], pos[:, 1]
    state[:, VX] = model.speed * np.cos(heading)
    state[:, VY] = model.speed * np.sin(heading)
    return state


def reflect(pos: np.ndarray, vel: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Fold positions into [0, size] by mirror reflection; flip velocity on an odd number of bounces."""
    pos, vel = np.asarray(pos, dtype=np.float64), np.asarray(vel, dtype=np.float64)
    outside = (pos < 0.0) | (pos > size)
    if not outside.any():  # the common case: nobody crossed a wall
        return pos, vel
    pos, vel = pos.copy(), vel.copy()
    p = pos[outside]
    folded = np.mod(p, 2.0 * size)
    # Walls crossed (touching a wall is not crossing it): 1 in (size, 2 size] or [-size, 0), ...
    crossings = np.where(p >= 0, np.maximum(np.ceil(p / size) - 1, 0), np.ceil(-p / size))
    pos[outside] = np.where(folded > size, 2.0 * size - folded, folded)
    vel[outside] = np.where(crossings % 2 == 1, -vel[outside], vel[outside])
    return pos, vel


def reflect_states(states: np.ndarray, length: float, width: float) -> np.ndarray:
    """Reflect every state of ``states`` back into the region (positions mirrored, velocities flipped)."""
    out = states.copy()
    out[..., X], out[..., VX] = reflect(states[..., X], states[..., VX], length)
    out[..., Y], out[..., VY] = reflect(states[..., Y], states[..., VY], width)
    return out


def propagate(states: np.ndarray, dt: float, length: float, width: float) -> np.ndarray:
    """Deterministic constant-velocity motion ``Phi x`` followed by reflection at the border."""
    moved = states.copy()
    moved[..., X] += dt * states[..., VX]
    moved[..., Y] += dt * states[..., VY]
    return reflect_states(moved, length, width)


def step_states(states: np.ndarray, noise: np.ndarray, model: TargetModel, dt: float = 1.0) -> np.ndarray:
    """One step of Eq. 2: ``Phi x + gamma`` with ``gamma = sqrt(q dt) * noise``, then reflection.

    ``noise`` holds standard normal draws of the same shape as ``states``; drawing them outside
    keeps the random stream independent of anything but the step count (common random numbers
    across planners).
    """
    moved = states + np.sqrt(model.process_noise * dt) * noise
    moved[..., X] += dt * states[..., VX]
    moved[..., Y] += dt * states[..., VY]
    return reflect_states(moved, model.length, model.width)
