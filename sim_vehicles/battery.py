"""A multirotor's LiPo pack: what it draws in each flight phase, what it has left, what its voltage says.

Why a model of its own: a ground station that plans returns and battery swaps needs batteries that empty
the way real ones do -- faster in a climb than in a hover, a voltage that hardly moves for most of the
pack and then falls off a cliff -- and the autopilot's failsafes and the telemetry must read one and the
same pack.  Pure: no time, no I/O; the autopilot hands in the flight phase and the simulated ``dt``.

The pack is sized by its hover endurance: ``hover_s`` simulated seconds of hover empty a full pack, so the
hover current is the capacity over that time.  A climb draws ``climb_factor`` times as much, flying across
``cruise_factor`` times, a descent ``DESCEND_FACTOR`` times, idling motors on the ground
``GROUND_FACTOR`` times, and a disarmed vehicle only its avionics (``idle_amps``).  The voltage is
``cells`` times the open-circuit voltage of a LiPo cell at the remaining charge (:data:`CELL_CURVE`),
less the sag under load: ``hover_sag`` volts a cell at the hover current, in proportion to the current.
The sag is tied to the hover current rather than to a resistance in ohms so that a pack shrunk to a few
simulated minutes for a test (hundreds of amps) still shows the voltages of a real flight.

``flat`` is the default battery, for flights where the battery is not the point: the hover current
whenever armed (on the ground too), nothing disarmed, no phases -- a linear drain over ``hover_s`` of
armed time, and no fall when it is empty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

# Open-circuit voltage of one LiPo cell (V) at the remaining fraction of its charge: 4.20 V full, about
# 3.7-3.85 V over the long middle, a steep fall below 10 %, 3.30 V empty.
CELL_CURVE = (
    (0.00, 3.30), (0.03, 3.45), (0.05, 3.55), (0.10, 3.68), (0.15, 3.72), (0.20, 3.74), (0.30, 3.77),
    (0.40, 3.80), (0.50, 3.84), (0.60, 3.88), (0.70, 3.94), (0.80, 4.01), (0.90, 4.09), (1.00, 4.20),
)  # fmt: skip
_CURVE_X = np.array([x for x, _ in CELL_CURVE])
_CURVE_V = np.array([v for _, v in CELL_CURVE])
CELL_FULL, CELL_EMPTY = CELL_CURVE[-1][1], CELL_CURVE[0][1]

# flight phases
IDLE, GROUND, HOVER, CLIMB, CRUISE, DESCEND = "idle", "ground", "hover", "climb", "cruise", "descend"
CLIMB_MPS = 0.5  # vertical speed (m/s) above which the vehicle climbs (below minus it, descends)
CRUISE_MPS = 1.0  # horizontal speed (m/s) above which it flies across
GROUND_FACTOR = 0.15  # armed on the ground: the motors spin at idle
DESCEND_FACTOR = 0.85  # descending takes less power than holding altitude


def cell_voltage(remaining: float) -> float:
    """Open-circuit voltage of one cell at ``remaining`` (0..1; clipped), from :data:`CELL_CURVE`."""
    return float(np.interp(min(1.0, max(0.0, remaining)), _CURVE_X, _CURVE_V))


def phase_of(armed: bool, in_air: bool, vel: Any) -> str:
    """The flight phase that sets the current: from the armed state, the land detector, the ENU velocity."""
    if not armed:
        return IDLE
    if not in_air:
        return GROUND
    vz = float(vel[2])
    if vz > CLIMB_MPS:
        return CLIMB
    if vz < -CLIMB_MPS:
        return DESCEND
    return CRUISE if math.hypot(float(vel[0]), float(vel[1])) > CRUISE_MPS else HOVER


@dataclass(frozen=True)
class Pack:
    """What a pack is: its size, its cells, and how hard each phase of flight pulls on it."""

    capacity_mah: float = 5000.0
    cells: int = 4
    hover_s: float = 1800.0  # simulated seconds of hover from full to empty
    climb_factor: float = 1.35
    cruise_factor: float = 1.1
    idle_amps: float = 0.5
    hover_sag: float = 0.06  # V a cell at the hover current (a 4S 5 Ah pack's ~16 mOhm at 15 A)
    flat: bool = False

    @property
    def hover_amps(self) -> float:
        return self.capacity_mah * 3.6 / self.hover_s  # mAh x 3.6 = A s

    def draw(self, phase: str) -> float:
        """The current (A) in ``phase``."""
        hover = self.hover_amps
        if self.flat:
            return 0.0 if phase == IDLE else hover
        factors = {
            GROUND: GROUND_FACTOR,
            HOVER: 1.0,
            CLIMB: self.climb_factor,
            CRUISE: self.cruise_factor,
            DESCEND: DESCEND_FACTOR,
        }
        return self.idle_amps if phase == IDLE else hover * factors[phase]


@dataclass
class Battery:
    """One pack in use: the charge taken from it so far and the current it gives now."""

    pack: Pack
    consumed_mah: float = 0.0
    energy_wh: float = 0.0
    amps: float = 0.0

    @classmethod
    def charged(cls, pack: Pack, remaining: float = 1.0) -> Battery:
        """A pack at ``remaining`` of its charge (a boot at ``emulator.battery_initial``)."""
        return cls(pack, consumed_mah=(1.0 - min(1.0, max(0.0, remaining))) * pack.capacity_mah)

    @property
    def remaining(self) -> float:
        """The true remaining fraction of the charge, 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / self.pack.capacity_mah)

    @property
    def remaining_mah(self) -> float:
        return max(0.0, self.pack.capacity_mah - self.consumed_mah)

    @property
    def empty(self) -> bool:
        return self.consumed_mah >= self.pack.capacity_mah

    @property
    def resting_voltage(self) -> float:
        """The pack's open-circuit voltage (V): what it shows with no load."""
        return self.pack.cells * cell_voltage(self.remaining)

    @property
    def voltage(self) -> float:
        """The pack's voltage under the present current (V)."""
        pack = self.pack
        return max(0.0, self.resting_voltage - pack.cells * pack.hover_sag * self.amps / pack.hover_amps)

    @property
    def time_remaining_s(self) -> float | None:
        """Seconds until empty at the present current; None while nothing is drawn."""
        return self.remaining_mah * 3.6 / self.amps if self.amps > 0.0 else None

    def step(self, dt: float, phase: str) -> None:
        """``dt`` simulated seconds in ``phase``: the current it draws, the charge and the energy that go."""
        self.amps = self.pack.draw(phase)
        if dt <= 0.0:
            return
        self.energy_wh += self.voltage * self.amps * dt / 3600.0
        self.consumed_mah = min(self.pack.capacity_mah, self.consumed_mah + self.amps * dt / 3.6)

    def swap(self) -> None:
        """A full pack in its place."""
        self.consumed_mah = self.energy_wh = 0.0


def pack_of(emu: Any) -> Pack:
    """The pack an ``[emulator]`` section describes (:class:`sim_vehicles.config.EmulatorConfig`).

    Without ``battery_minutes`` it is the flat pack of ``battery_flight_time``; with it, the realistic one.
    """
    if emu.battery_minutes is None:
        return Pack(
            capacity_mah=emu.battery_capacity_mah,
            cells=emu.battery_cells,
            hover_s=emu.battery_flight_time,
            hover_sag=emu.battery_hover_sag,
            flat=True,
        )
    return Pack(
        capacity_mah=emu.battery_capacity_mah,
        cells=emu.battery_cells,
        hover_s=emu.battery_minutes * 60.0,
        climb_factor=emu.battery_climb_factor,
        cruise_factor=emu.battery_cruise_factor,
        idle_amps=emu.battery_idle_amps,
        hover_sag=emu.battery_hover_sag,
    )


def battery_of(emu: Any, charge: float | None = None) -> Battery:
    """A vehicle's battery at boot: the configured pack at ``charge`` (default ``battery_initial``)."""
    return Battery.charged(pack_of(emu), emu.battery_initial if charge is None else charge)
