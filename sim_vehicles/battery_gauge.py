"""What a vehicle *reports* about its battery, which need not be the truth: the faults a GCS must survive.

Why: a ground station that plans returns on ``battery_remaining`` alone flies a vehicle into the ground the
day its fuel gauge lies.  Real gauges do: no battery monitor at all, an unknown percentage, a jump when the
estimator re-converges, a capacity set wrong, a frozen value.  ``sim_vehicles spawn --battery-fault
SYSID:KIND`` gives one vehicle such a gauge.  The true battery drains underneath as ever, and the
autopilot's failsafes act on the truth (a real autopilot acts on its own sensors, not on what it tells the
GCS); only SYS_STATUS and BATTERY_STATUS carry the lie.

* ``none`` -- no battery monitor: battery_remaining -1, voltage UINT16_MAX, current -1, no BATTERY_STATUS.
* ``minus-one`` -- the percentage is unknown (-1) but voltage and current are valid.
* ``jump`` -- once, in flight, when the true remaining has fallen ``JUMP_AFTER`` below its value at that
  take-off, the percentage jumps up by ``JUMP_POINTS`` and then drains on from there.
* ``contradict`` -- the percentage drains as if the pack were ``CONTRADICT_SCALE`` times its size (a wrong
  BATT_CAPACITY), so it stays high while the voltage falls to empty.
* ``stuck`` -- the percentage freezes at its value at the first take-off, for good.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim_vehicles.battery import Battery

FAULTS = ("none", "minus-one", "jump", "contradict", "stuck")
JUMP_POINTS = 0.30
JUMP_AFTER = 0.30
CONTRADICT_SCALE = 4.0


@dataclass(frozen=True)
class Reading:
    """The battery as reported: None where the message says "unknown"."""

    remaining: float | None  # 0..1
    volts: float | None
    amps: float | None
    consumed_mah: float | None
    energy_wh: float | None
    time_s: float | None  # until empty at the present draw, by the reported remaining


@dataclass
class Gauge:
    """One vehicle's battery monitor: the fault it has (None: honest) and what the fault remembers."""

    fault: str | None = None
    takeoff_remaining: float | None = None  # the true remaining at the latest take-off
    frozen: float | None = None  # ``stuck``: the value at the first take-off
    jumped: bool = False
    airborne: bool = False

    def __post_init__(self) -> None:
        if self.fault is not None and self.fault not in FAULTS:
            raise ValueError(f"battery fault {self.fault!r}: one of {', '.join(FAULTS)}")

    def observe(self, battery: Battery, in_air: bool) -> None:
        """One tick: note take-offs, and whether the ``jump`` is due."""
        if in_air and not self.airborne:
            self.takeoff_remaining = battery.remaining
            if self.frozen is None:
                self.frozen = battery.remaining
        self.airborne = in_air
        if (
            self.fault == "jump"
            and in_air
            and not self.jumped
            and self.takeoff_remaining is not None
            and battery.remaining <= self.takeoff_remaining - JUMP_AFTER
        ):
            self.jumped = True

    def reading(self, battery: Battery) -> Reading | None:
        """What SYS_STATUS and BATTERY_STATUS say; None: no battery monitor (``none``)."""
        fault = self.fault
        if fault == "none":
            return None
        remaining: float | None = battery.remaining
        capacity = battery.pack.capacity_mah
        if fault == "minus-one":
            remaining = None
        elif fault == "jump" and self.jumped:
            remaining = min(1.0, battery.remaining + JUMP_POINTS)
        elif fault == "contradict":
            capacity *= CONTRADICT_SCALE
            remaining = max(0.0, 1.0 - battery.consumed_mah / capacity)
        elif fault == "stuck" and self.frozen is not None:
            remaining = self.frozen
        amps = battery.amps
        time_s = remaining * capacity * 3.6 / amps if remaining is not None and amps > 0.0 else None
        return Reading(remaining, battery.voltage, amps, battery.consumed_mah, battery.energy_wh, time_s)
