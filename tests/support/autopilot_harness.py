"""The emulated autopilot alone, on simulated time and without sockets: one vehicle and a clock to tick it.

Why shared: the unit tests of the autopilot's flavours and of its onboard limits build the same
vehicle (a 500 m fence around the test region, a quick climb) and advance it the same way; only the
ceiling, the flavour and the settings under test differ.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim_vehicles.autopilot import Autopilot, Fence, default_params
from sim_vehicles.config import EmulatorConfig
from sim_vehicles.flavours import PX4, EmulatedFlavour

DT = 0.05  # the world step, simulated seconds


def make_autopilot(ceiling: float, flavour: EmulatedFlavour = PX4, **emu) -> Autopilot:
    """Vehicle 1 on the ground at (200, 200) with these ``[emulator]`` settings, under ``ceiling`` m."""
    cfg = EmulatorConfig(max_speed_up=10.0, max_speed_down=10.0, land_speed=3.0, **emu)
    fence = Fence(-50.0, -50.0, 450.0, 450.0, ceiling=ceiling)
    return Autopilot(
        1,
        np.array([200.0, 200.0, 0.0]),
        default_params(cfg, ceiling, 1, flavour),
        fence,
        cfg.battery_flight_time,
        soc=cfg.battery_initial,
        flavour=flavour,
    )


def run(ap: Autopilot, t: float, seconds: float, until: Callable[[Autopilot], bool] | None = None) -> float:
    """Tick ``ap`` from ``t`` for ``seconds`` (or until ``until(ap)`` holds); the simulated time reached."""
    for _ in range(round(seconds / DT)):
        t += DT
        ap.tick(t, DT)
        if until is not None and until(ap):
            break
    return t
