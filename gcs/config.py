"""The ground station's configuration: the shared sections plus tracker, planner and ``[gcs]``.

The sections both programs read (region, tree, targets, sensor, mission, origin, ...) are the shared
core's (:mod:`vehicles.core.config`); the ground station adds the ones only it reads: the tracker
and the planner (offline and live), and ``[gcs]`` (:mod:`gcs.config_gcs`, how the live GCS flies).
The emulator's ``[emulator]`` is the emulator's (:mod:`sim_vehicles.config`) and is passed over here.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, field_validator, model_validator

from gcs.config_gcs import GcsConfig, column_pitch

if TYPE_CHECKING:
    from gcs.model.transit import TransitModel
from vehicles.core.config import LIVE_DEFAULT_CONFIG, ConfigError, ConfigSection, SharedConfig, load_sections

# The offline default, the paper's Section V (its 4096 m field puts the root at 2048 m: it cannot be flown under
# 120 m), ships inside the package (package data beside this module); config/paper.toml links to it.
DEFAULT_CONFIG = Path(__file__).resolve().parent / "paper.toml"


class TrackerConfig(ConfigSection):
    """The per-target constant-velocity Kalman filters on the ground station."""

    process_noise: float = Field(1.0, gt=0, description="Q-bar = process_noise * I4, used in every predict")
    initial_position_var: float = Field(100.0, gt=0)
    initial_velocity_var: float = Field(25.0, gt=0)


class PlannerConfig(ConfigSection):
    """Which planner moves the MAVs, and the paper's alpha (how many targets against how well)."""

    name: str = "paper"
    alpha: float = Field(0.5, ge=0, le=1)


class VehicleModelConfig(ConfigSection):
    """``[vehicle_model]``: how long an offline step lasts (``gcs simulate``, ``gcs experiments``).

    ``instant`` is the paper's: every step ``mission.step_seconds``, the MAVs at their new nodes at once.
    ``transit``: a step lasts the lockstep move a real fleet flies (:mod:`gcs.model.transit`) at these
    speeds, plus ``settle_s`` and ``overhead_s`` -- ArduCopter's defaults below; the overhead is what a
    SITL flight measured beyond the phases (docs/open-world.md).

    Batteries and relief (offline only; the live GCS reads its vehicles' batteries and ``[gcs]``): with
    ``endurance_s`` set every vehicle hovers that long on a full battery, goes home by the live GCS's rule
    (:mod:`gcs.model.endurance`) and a spare relieves it; unset, A stays constant, as in the paper.
    """

    kind: Literal["instant", "transit"] = "instant"
    horizontal_mps: float = Field(
        5.0, gt=0, le=50, description="guided speed across (ArduCopter WPNAV_SPEED)"
    )
    up_mps: float = Field(2.5, gt=0, le=20, description="climb rate (WPNAV_SPEED_UP)")
    down_mps: float = Field(1.5, gt=0, le=20, description="descent rate (WPNAV_SPEED_DN)")
    accel_mps2: float = Field(1.0, gt=0, le=20, description="acceleration (WPNAV_ACCEL)")
    settle_s: float = Field(
        1.0, ge=0, le=600, description="dwell at the nodes before observing ([gcs] settle_s)"
    )
    overhead_s: float = Field(0.0, ge=0, le=600, description="per step beyond the phases: command latency")
    approach_s: float = Field(
        0.0,
        ge=0,
        le=600,
        description="per phase that moves anyone: the last metres to "
        "the waypoint (ArduCopter SITL 4.0.7: about 15 s, docs/open-world.md)",
    )
    endurance_s: float | None = Field(
        None,
        gt=0,
        le=36_000,
        description="offline batteries: hover endurance "
        "(s) on a full battery, drained over simulated time; unset = no batteries, "
        "A constant (gcs simulate --battery-minutes)",
    )
    spares: int = Field(
        0,
        ge=0,
        le=1000,
        description="offline relief: vehicles ready on the ground with full "
        "batteries besides the A of the plan (--spares)",
    )
    swap_s: float = Field(
        120.0,
        ge=0,
        description="offline relief: seconds on the ground from a landing to a full "
        "battery (the swap), then a spare; inf = never, a landed vehicle stays down "
        "(--swap-seconds)",
    )
    reserve: float | None = Field(
        None,
        ge=0,
        lt=1,
        description="offline relief: a vehicle goes home when its "
        "battery, less 1.5 x the way home, falls to this fraction; unset = [gcs] "
        "battery_reserve (--battery-reserve)",
    )
    land_mps: float = Field(
        0.5,
        gt=0,
        le=20,
        description="offline relief: landing speed, the last part of the way home (ArduCopter LAND_SPEED)",
    )
    pad_x: float | None = Field(
        None,
        description="offline relief: east of the origin of slot 0's home pad (m); "
        "unset = the region's centre (as the emulator's spawn_x)",
    )
    pad_y: float | None = Field(
        None,
        description="offline relief: north of the origin of the home pads (m); unset = the region's centre",
    )
    pad_spacing_m: float = Field(
        5.0,
        ge=0,
        le=1000,
        description="offline relief: slot i's pad lies i x this east "
        "of slot 0's (as the emulator's spawn_spacing)",
    )

    @field_validator("swap_s")
    @classmethod
    def _swap(cls, v: float) -> float:
        if math.isfinite(v) and v > 36_000:
            raise ValueError("at most 36000 s, or inf (never swapped)")
        return v

    @model_validator(mode="after")
    def _relief(self) -> VehicleModelConfig:
        if self.spares and self.endurance_s is None:
            raise ValueError(
                f"spares = {self.spares} needs endurance_s (--battery-minutes): spares relieve only "
                "vehicles whose batteries run down"
            )
        return self

    def transit(self, layer_m: float) -> TransitModel | None:
        from gcs.model.transit import TransitModel

        if self.kind == "instant":
            return None
        return TransitModel(
            self.horizontal_mps,
            self.up_mps,
            self.down_mps,
            self.accel_mps2,
            self.settle_s,
            self.overhead_s,
            layer_m,
            self.approach_s,
        )


class Config(SharedConfig):
    """The ground station's view of a mission file; every section has the paper's Section V defaults."""

    tracker: TrackerConfig = TrackerConfig()
    planner: PlannerConfig = PlannerConfig()
    gcs: GcsConfig = GcsConfig()
    vehicle_model: VehicleModelConfig = VehicleModelConfig()


def load_config(
    path: Path | str | None = None,
    overrides: dict[str, Any] | None = None,
    flags: dict[str, str] | None = None,
    default: Path = DEFAULT_CONFIG,
) -> Config:
    """Load ``path`` (default: ``default``, the paper's setup), apply dotted ``overrides``, validate.

    ``flags`` names the command-line flag behind each override, for error messages.  Raises
    :class:`ConfigError` with a readable message for any problem.
    """
    return load_sections(Config, path, overrides, flags, default)


def load_live_config(
    path: Path | str | None = None,
    overrides: dict[str, Any] | None = None,
    flags: dict[str, str] | None = None,
) -> Config:
    """What ``gcs serve`` loads: ``path``, or the embedded live default.

    Why a separate default: the paper's 4096 m region puts the root at 2048 m, which no vehicle may
    fly under a 120 m ceiling, so the live commands would refuse to start without ``--config``.
    ``sim_vehicles spawn`` falls back to the same file (``vehicles/core/live.toml``, the same file as
    ``config/demo.toml``), so with no flags at all both sides agree on one flyable field.
    """
    return load_sections(Config, path, overrides, flags, LIVE_DEFAULT_CONFIG)


def check_envelope(cfg: Config) -> None:
    """Refuse a config whose commanded positions could leave the safety envelope.

    Every hover point is ``z_node + i * vertical_spacing`` (slot i), so the highest is the root's
    altitude plus (A - 1) spacings, the lowest the leaves' altitude.  Layers of two tree levels
    must not interleave (else two vehicles could fly level with each other), and the smallest
    vertical gap between any two layers must keep the separation.  With ``gcs.deconfliction = "cells"``
    the cells' own rules apply instead (:func:`cells_problems`).  Raises ``ConfigError``.
    """
    gcs_cfg = cfg.gcs
    if gcs_cfg.deconfliction == "cells":
        problems = cells_problems(cfg) + _stream_problems(gcs_cfg)
        if problems:
            raise ConfigError("\n".join(problems))
        return
    tree = cfg.tree_geometry()
    a = cfg.mission.mavs
    top = float(tree.altitude[0]) + (a - 1) * gcs_cfg.vertical_spacing_m
    bottom = float(tree.z0)
    problems = []
    if top > gcs_cfg.ceiling_m:
        problems.append(
            f"gcs.ceiling_m = {gcs_cfg.ceiling_m}: the root's altitude {tree.altitude[0]:.1f} m plus {a - 1} x "
            f"gcs.vertical_spacing_m = {top:.1f} m is above the ceiling (smaller region, wider camera, or fewer levels)"
        )
    if bottom < gcs_cfg.min_altitude_m:
        problems.append(
            f"gcs.min_altitude_m = {gcs_cfg.min_altitude_m}: the leaves' altitude z0 = {bottom:.1f} m "
            "is below the minimum"
        )
    stack = (a - 1) * gcs_cfg.vertical_spacing_m
    if a > 1 and stack >= bottom:
        problems.append(
            f"gcs.vertical_spacing_m = {gcs_cfg.vertical_spacing_m}: {a} layers span {stack:.1f} m, not less than the "
            f"leaves' altitude {bottom:.1f} m, so layers of two tree levels would interleave"
        )
    gap = min(gcs_cfg.vertical_spacing_m, bottom - stack) if a > 1 else math.inf
    if gap < gcs_cfg.separation_m:
        problems.append(
            f"gcs.separation_m = {gcs_cfg.separation_m}: the smallest vertical gap between layers is {gap:.1f} m"
        )
    leaf_side = min(cfg.region.length, cfg.region.width) / tree.leaves_per_side
    if a > 1 and gcs_cfg.spread_m > 0:
        chord = 2 * gcs_cfg.spread_m * math.sin(math.pi / a)
        if chord < gcs_cfg.separation_m:
            problems.append(
                f"gcs.spread_m = {gcs_cfg.spread_m}: slots around a node are only {chord:.1f} m apart, less than "
                f"gcs.separation_m = {gcs_cfg.separation_m}"
            )
    if leaf_side / math.sqrt(2) - 2 * gcs_cfg.spread_m < gcs_cfg.separation_m:
        problems.append(
            f"gcs.spread_m = {gcs_cfg.spread_m}: slots of neighbouring nodes could come closer than gcs.separation_m "
            f"(leaf side {leaf_side:.1f} m)"
        )
    if gcs_cfg.takeoff_altitude_m + stack > gcs_cfg.ceiling_m:
        problems.append(
            f"gcs.takeoff_altitude_m = {gcs_cfg.takeoff_altitude_m}: the take-off layers exceed the ceiling"
        )
    problems += _stream_problems(gcs_cfg)
    if problems:
        raise ConfigError("\n".join(problems))


def _stream_problems(gcs_cfg: GcsConfig) -> list[str]:
    if gcs_cfg.setpoint_expiry_s * gcs_cfg.setpoint_hz < 2:
        return [
            (
                f"gcs.setpoint_expiry_s = {gcs_cfg.setpoint_expiry_s}: shorter than two setpoint periods at "
                f"gcs.setpoint_hz = {gcs_cfg.setpoint_hz}, so a stream would expire between two renewals"
            )
        ]
    return []


def cells_problems(cfg: Config) -> list[str]:
    """Why the cells (``gcs.deconfliction = "cells"``) cannot keep this fleet apart in this field.

    Columns of one node are ``column_pitch_m`` apart, columns of two nodes at least the grid
    clearance (:func:`gcs.mission.deconflict.grid_clearance`); transit layers sit above a level and
    below the next one, the root's under the ceiling; the take-off altitude under the leaves.
    """
    import numpy as np

    from gcs.mission.deconflict import cell_grid, grid_clearance

    gcs_cfg = cfg.gcs
    tree = cfg.tree_geometry()
    a = cfg.mission.mavs
    pitch = column_pitch(gcs_cfg)
    sep = gcs_cfg.separation_m
    levels = np.unique(tree.altitude)
    transit = gcs_cfg.transit_layers * gcs_cfg.vertical_spacing_m
    problems = []
    # a stage starts when every vehicle is within arrive_tolerance_m of its point: two neighbours may
    # each be that far off toward each other, and the safety layer would hold them for good
    need = sep + 2 * gcs_cfg.arrive_tolerance_m
    if pitch < need:
        problems.append(
            f"gcs.column_pitch_m = {pitch}: columns of one node closer than gcs.separation_m + 2 x "
            f"gcs.arrive_tolerance_m = {need:g}"
        )
    if gcs_cfg.vertical_spacing_m < need:
        problems.append(
            f"gcs.vertical_spacing_m = {gcs_cfg.vertical_spacing_m}: transit layers closer than "
            f"gcs.separation_m + 2 x gcs.arrive_tolerance_m = {need:g}"
        )
    top = float(levels[-1]) + transit
    if top > gcs_cfg.ceiling_m:
        problems.append(
            f"gcs.ceiling_m = {gcs_cfg.ceiling_m}: the root's altitude {levels[-1]:.1f} m plus "
            f"{gcs_cfg.transit_layers} transit layers x gcs.vertical_spacing_m = {top:.1f} m is above the ceiling"
        )
    gap = float(np.diff(levels).min()) if len(levels) > 1 else math.inf
    if transit + sep > gap:
        problems.append(
            f"gcs.transit_layers = {gcs_cfg.transit_layers}: {transit:.1f} m of transit layers plus the "
            f"separation do not fit the {gap:.1f} m between two tree levels"
        )
    if float(tree.z0) < gcs_cfg.min_altitude_m:
        problems.append(
            f"gcs.min_altitude_m = {gcs_cfg.min_altitude_m}: the leaves' altitude z0 = {tree.z0:.1f} m is "
            "below the minimum"
        )
    if gcs_cfg.takeoff_altitude_m + sep > float(tree.z0):
        problems.append(
            f"gcs.takeoff_altitude_m = {gcs_cfg.takeoff_altitude_m}: not gcs.separation_m = {sep} under "
            f"the leaves' altitude z0 = {tree.z0:.1f} m"
        )
    leaf_side = min(cfg.region.length, cfg.region.width) / tree.leaves_per_side
    clearance = grid_clearance(leaf_side, cell_grid(a, pitch))
    if clearance < sep:
        problems.append(
            f"mission.mavs = {a}: {a} columns {pitch} m apart in a {leaf_side:.1f} m leaf cell leave "
            f"columns of two nodes {clearance:.1f} m apart, less than gcs.separation_m = {sep} (a "
            "larger leaf cell, a smaller gcs.column_pitch_m and gcs.separation_m, or fewer vehicles)"
        )
    return problems
