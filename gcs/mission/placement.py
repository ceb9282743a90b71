"""Where each vehicle hovers: the take-off altitude, the hover points of a plan, each vehicle's layers.

A mixin of :class:`gcs.mission.flight.Mission`, typed against :class:`gcs.mission.host.MissionHost`.
It is the one place that turns the planner's node indices into the points the vehicles are flown to,
for both deconfliction schemes of ``gcs.deconfliction`` (the geometry itself is pure, in
:mod:`gcs.mission.deconflict`):

* ``layers``: slot i flies i ``vertical_spacing_m`` above the node's altitude, spread around the node;
* ``cells``: every vehicle at the node's altitude, in a column of the node's cell; ``columns`` keeps
  who stands in which column, so that the next move knows who stays where.
"""

from __future__ import annotations

import numpy as np

from gcs.config_gcs import column_pitch
from gcs.mission.deconflict import (
    assign_columns,
    cell_grid,
    column_points,
    deal_nearest,
    hover_points,
    slot_offsets,
)
from gcs.mission.host import MissionHost


class Placement:
    def takeoff_altitude(self: MissionHost, sysid: int) -> float:
        """Layers: slot i takes off i spacings higher; cells: all at one altitude, each in its spawn column."""
        if self.gcs_cfg.deconfliction == "cells":
            return self.gcs_cfg.takeoff_altitude_m
        return self.gcs_cfg.takeoff_altitude_m + self.slot[sysid] * self.gcs_cfg.vertical_spacing_m

    def hover(
        self: MissionHost,
        plan: list[int],
        nodes: list[int],
        commit: bool = False,
        start: np.ndarray | None = None,
    ) -> np.ndarray:
        """(n, 3) hover points of ``plan`` at ``nodes`` (see gcs/mission/deconflict.py); ``commit``
        (cells): the columns are taken, so the next move knows who stays where."""
        if self.gcs_cfg.deconfliction == "layers":
            offsets = slot_offsets(self.mavs, self.gcs_cfg.spread_m, self.gcs_cfg.vertical_spacing_m)
            return hover_points(self.tree, nodes, [self.slot[s] for s in plan], offsets)
        grid = cell_grid(self.mavs, column_pitch(self.gcs_cfg))
        old = np.array([self.columns.get(s, (-1, -1)) for s in plan], dtype=np.int64).reshape(-1, 2)
        cols = assign_columns(np.asarray(nodes), old[:, 0], old[:, 1], len(grid))
        moved = (old[:, 0] != np.asarray(nodes)) & (
            cols != old[:, 1]
        )  # arrivals that did not keep their index
        cols = deal_nearest(self.tree, np.asarray(nodes), cols, grid, start, moved)
        if commit:
            self.columns.update({s: (int(k), int(c)) for s, k, c in zip(plan, nodes, cols)})
        return column_points(self.tree, np.asarray(nodes), cols, grid)

    def lattices(self: MissionHost, sysids: list[int]) -> list[np.ndarray] | None:
        """Each vehicle's own altitudes: its slot's layer at every tree level (distinct across slots).

        Cells: none (no regroup; the columns keep the vehicles apart)."""
        if self.gcs_cfg.deconfliction == "cells":
            return None
        levels = np.unique(self.tree.altitude)
        return [levels + self.slot[s] * self.gcs_cfg.vertical_spacing_m for s in sysids]
