"""Batteries, returns and spares offline: the live relief (:mod:`gcs.mission.relief`) as arrays, R runs x A slots.

Why: a mission longer than a battery flies with fewer MAVs while packs are swapped.  How many spares keep A
airborne for Gamma steps, and what the gaps cost in g, is a question for many seeded offline runs, not for a
field day -- so ``gcs simulate`` takes the live GCS's battery model and relief policy:

* every vehicle's battery drains at its hover rate, 1 / ``endurance_s`` per simulated second, from its take-off;
* it goes home when its battery no longer covers the way home -- down in its column to the return altitude,
  across to its slot's pad, landing (:func:`return_seconds`, the live formula) -- times ``RETURN_FACTOR``, plus
  the reserve; vehicles whose packs run down together go in turn, the return layers shared
  (:func:`latest_departures`, the live ``Relief._departures``), and one that finds every layer taken waits
  where it is;
* while its slot is empty (its vehicle on its way home, or no spare) the slot's MAV neither observes nor
  affects the others' choices; a spare with a full battery takes the slot once the leaver is down at the return
  altitude, climbs to the slot's take-off layer and joins at the next step at
  :func:`gcs.model.planners.entry.entry_node`; a landed vehicle is a spare again ``swap_s`` after landing.

Offline, decisions fall on step boundaries (the live GCS judges every tick): a vehicle stays for the next step
only if at that step's end -- its battery drained by the step, at its next node -- its latest departure has not
passed; else it leaves now, at most one step early.  Nothing here draws a random number, so a run's tracks,
noise and planner draws are the same with or without relief: comparisons over spares are paired.  Pure numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gcs.model.planners.entry import entry_node
from gcs.model.transit import TransitModel, leg_seconds
from vehicles.core.config import ConfigError
from vehicles.core.quadtree import QuadTree

if TYPE_CHECKING:
    from gcs.config import Config

RETURN_FACTOR = 1.5  # = gcs.mission.relief.RETURN_FACTOR (tests/test_offline_relief.py checks they agree)


@dataclass(frozen=True)
class ReliefSpec:
    """The battery model and the relief policy of one offline mission (scalars and tuples: it is hashed)."""

    endurance_s: float  # hover endurance on a full battery
    spares: int  # vehicles on the ground, full, besides the A of the plan
    swap_s: float  # on the ground from landing to a full battery; inf = never
    reserve: float  # fraction left beyond 1.5 x the way home
    horizontal: float  # m/s, and the rest of the vehicles' speeds ([vehicle_model])
    up: float
    down: float
    accel: float
    land: float
    return_alt: float  # the altitude the way home crosses at (the live return_altitude)
    return_layers: tuple[float, ...]  # one returning vehicle each: return_alt, and below it
    takeoff_alt: float  # slot i's spare climbs to takeoff_alt + i x layer_m
    layer_m: float  # slot i hovers i x this above its node ([gcs] vertical_spacing_m)
    pads: tuple[tuple[float, float], ...]  # (A,) home pad of each slot, region frame

    @property
    def drain(self) -> float:
        """Fraction of a battery per second in the air."""
        return 1.0 / self.endurance_s

    def pad_array(self) -> np.ndarray:
        return np.array(self.pads, dtype=float).reshape(-1, 2)

    def launch_points(self) -> np.ndarray:
        """(A, 3) where a spare waits to join: above its slot's pad, at the slot's take-off layer."""
        pads = self.pad_array()
        z = self.takeoff_alt + self.layer_m * np.arange(len(pads))
        return np.column_stack([pads, z])

    def climb_seconds(self) -> np.ndarray:
        """(A,) a spare's climb from its pad to its slot's take-off layer."""
        return leg_seconds(self.launch_points()[:, 2], self.up, self.accel)


def relief_spec(cfg: Config) -> ReliefSpec | None:
    """The relief of ``cfg`` (None without ``vehicle_model.endurance_s``); refuses a battery that cannot even
    fly out to the farthest hover point and home again (it would send each spare home as it joins)."""
    vm, g = cfg.vehicle_model, cfg.gcs
    if vm.endurance_s is None:
        return None
    return_alt = (
        float(g.return_altitude_m)
        if g.return_altitude_m is not None
        else max(g.min_altitude_m, cfg.z0 - g.separation_m - 1.0)
    )
    x0 = vm.pad_x if vm.pad_x is not None else cfg.region.length / 2.0
    y0 = vm.pad_y if vm.pad_y is not None else cfg.region.width / 2.0
    a = cfg.mission.mavs
    spec = ReliefSpec(
        endurance_s=float(vm.endurance_s),
        spares=vm.spares,
        swap_s=float(vm.swap_s),
        reserve=float(g.battery_reserve if vm.reserve is None else vm.reserve),
        horizontal=vm.horizontal_mps,
        up=vm.up_mps,
        down=vm.down_mps,
        accel=vm.accel_mps2,
        land=vm.land_mps,
        return_alt=return_alt,
        return_layers=return_layers(return_alt),
        takeoff_alt=g.takeoff_altitude_m,
        layer_m=g.vertical_spacing_m,
        pads=tuple((x0 + vm.pad_spacing_m * i, y0) for i in range(a)),
    )
    check_feasible(spec, cfg.tree_geometry(), a)
    return spec


def check_feasible(spec: ReliefSpec, tree: QuadTree, mavs: int) -> None:
    """Raise ConfigError unless a full battery, less the reserve, covers the way out to every hover point and
    RETURN_FACTOR times the way home from it."""
    nodes = np.broadcast_to(np.arange(tree.kappa)[:, None], (tree.kappa, mavs))
    points = hover_points(tree, nodes, spec.layer_m)
    home = return_seconds(spec, points, spec.pad_array())
    need = launch_seconds(spec, points) + RETURN_FACTOR * home
    k, i = np.unravel_index(int(np.argmax(need)), need.shape)
    usable = (1.0 - spec.reserve) * spec.endurance_s
    if need[k, i] >= usable:
        raise ConfigError(
            f"vehicle_model.endurance_s = {spec.endurance_s:g} (--battery-minutes): a full battery less the reserve "
            f"{spec.reserve:.0%} lasts {usable:.0f} s, but slot {i} at node {k} ({points[k, i, 2]:.0f} m up) needs "
            f"{need[k, i] - RETURN_FACTOR * home[k, i]:.0f} s to get there and {RETURN_FACTOR} x {home[k, i]:.0f} s "
            "to get home: a longer endurance, a smaller field, or faster vehicles ([vehicle_model] speeds)"
        )


def hover_points(tree: QuadTree, nodes: np.ndarray, layer_m: float) -> np.ndarray:
    """(..., A, 3) where slot i hovers over its node: the node's centre, i x ``layer_m`` higher."""
    p = tree.centre[np.asarray(nodes, dtype=np.int64)].astype(float)
    p[..., 2] += layer_m * np.arange(p.shape[-2])
    return p


def return_seconds(spec: ReliefSpec, points: np.ndarray, pads: np.ndarray) -> np.ndarray:
    """(..., A) seconds home from ``points`` (..., A, 3) to the slots' ``pads`` (A, 2): the live
    ``gcs.mission.relief.return_seconds``, element by element -- down to the return altitude, across, land."""
    down = np.maximum(0.0, points[..., 2] - spec.return_alt)
    across = np.hypot(pads[..., 0] - points[..., 0], pads[..., 1] - points[..., 1])
    return (
        leg_seconds(down, spec.down, spec.accel)
        + leg_seconds(across, spec.horizontal, spec.accel)
        + spec.return_alt / spec.land
    )


def launch_seconds(spec: ReliefSpec, points: np.ndarray) -> np.ndarray:
    """(..., A) seconds from the pads to ``points``: the climb to the take-off layer, then up, across, down."""
    start = spec.launch_points()
    rise = points[..., 2] - start[:, 2]
    across = np.hypot(points[..., 0] - start[:, 0], points[..., 1] - start[:, 1])
    return (
        spec.climb_seconds()
        + leg_seconds(np.maximum(rise, 0.0), spec.up, spec.accel)
        + leg_seconds(across, spec.horizontal, spec.accel)
        + leg_seconds(np.maximum(-rise, 0.0), spec.down, spec.accel)
    )


def return_layers(return_alt: float) -> tuple[float, ...]:
    """The altitudes returns cross at, one vehicle each: one, the return altitude.  Every way home ends among
    the pads, a few metres apart, so two returns at once would meet there whatever their altitudes (live, the
    second would hold for the first): one at a time is what the departures are scheduled for."""
    return (float(return_alt),)


LATE_TOLERANCE_S = 1.0  # a layer free this little after a vehicle's latest departure still counts as in time


def latest_departures(
    deadline: np.ndarray, home: np.ndarray, active: np.ndarray, layer_free: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """((R, A) latest departure of each active slot, (R, A) whether it must leave now); the live rule too.

    Alone a vehicle may leave at its own ``deadline`` (seconds from now).  The return layers take one vehicle
    each for its way home (``home`` s), so the schedule is built backwards from the last deadline, each vehicle
    on the layer whose next user leaves latest, and off it (its way home done) before that one leaves.
    Then forwards from the layers as they are (``layer_free`` (R, L): seconds until each is free, the
    returns under way and waiting counted), in order of departure, each on the layer free first: a
    vehicle must leave now when its latest departure has come, or when the layer it needs will not be free
    by then (it waits for it, already out of the plan).  So packs that run down together go in turn, each as
    late as it can, and one return does not pull the others after it.  Inactive slots: +inf, never.
    """
    r = deadline.shape[0]
    rows = np.arange(r)
    due = active & np.isfinite(deadline)
    d = np.where(due, deadline, np.inf)
    avail = np.full(layer_free.shape, np.inf)
    starts = np.full(d.shape, np.inf)
    for j in np.argsort(-d, axis=1, kind="stable").T:  # latest deadline first
        k = np.argmax(avail, axis=1)
        on = due[rows, j]
        s = np.minimum(d[rows, j], avail[rows, k] - home[rows, j])  # gone from the layer before its next user
        starts[rows, j] = np.where(on, s, np.inf)
        avail[rows, k] = np.where(on, s, avail[rows, k])
    free = np.maximum(layer_free, 0.0)
    late = np.zeros(d.shape, dtype=bool)
    for j in np.argsort(starts, axis=1, kind="stable").T:  # earliest departure first
        k = np.argmin(free, axis=1)
        f, s, on = free[rows, k], starts[rows, j], due[rows, j]
        late[rows, j] = on & (s + LATE_TOLERANCE_S < f)
        free[rows, k] = np.where(on, np.maximum(f, s) + home[rows, j], f)
    return starts, due & ((starts <= 0.0) | late)


@dataclass(frozen=True)
class ReliefResult:
    """Per run: the returns, the joins, and how many MAVs were in the plan over the steps."""

    returns: np.ndarray  # (R,) int
    joins: np.ndarray  # (R,) int
    mean_airborne: np.ndarray  # (R,) mean over the steps of the MAVs observing
    mean_airborne_time: (
        np.ndarray
    )  # (R,) mean over simulated time of the MAVs in the plan (short steps weigh less)
    min_airborne: np.ndarray  # (R,) int
    lowest_landing: np.ndarray  # (R,) lowest battery a returner landed with (NaN: none landed)
    lowest_in_plan: np.ndarray  # (R,) lowest battery of a vehicle in the plan, at a step's end

    @staticmethod
    def concat(parts: list[ReliefResult]) -> ReliefResult:
        fields = ReliefResult.__dataclass_fields__
        return ReliefResult(**{f: np.concatenate([getattr(p, f) for p in parts]) for f in fields})


class Relief:
    """The batteries, returns and spares of R runs of A slots, stepped by :func:`gcs.offline_mission.run_batch`.

    Per step: :meth:`observe` (count who is up), the planner over the active slots, :meth:`join` (ready spares
    take their entry nodes), then until nobody else must go :meth:`step_seconds` and :meth:`leavers` /
    :meth:`depart` (the others replanned without the leavers), then :meth:`advance` by the step's length.
    """

    def __init__(self, spec: ReliefSpec, tree: QuadTree, nodes: np.ndarray) -> None:
        r, a = nodes.shape
        self.spec, self.tree = spec, tree
        self.pads = spec.pad_array()[:a]
        self.launch_at_pad = spec.launch_points()[:a]
        self.climb_s = spec.climb_seconds()[:a]
        self.layers = np.array(spec.return_layers)
        self.clock = np.zeros(r)  # simulated seconds since the first observation
        self.active = np.ones((r, a), dtype=bool)
        self.joined = np.zeros(
            (r, a), dtype=bool
        )  # joined at this step boundary (its move starts at its pad)
        self.charge = 1.0 - launch_seconds(spec, hover_points(tree, nodes, spec.layer_m)) * spec.drain
        self.launch_at = np.full((r, a), np.inf)  # an empty slot's spare: its take-off ...
        self.ready_at = np.full((r, a), np.inf)  # ... and when it is up at its layer
        self.free_at = np.full((r, a), -np.inf)  # an empty slot is free for a spare from then (leaver low)
        v = a + spec.spares
        self.avail = np.full((r, v), np.inf)  # per vehicle on the ground: when it has a full battery
        self.avail[:, : spec.spares] = 0.0
        self.release = np.full((r, v), -np.inf)  # per return: when its layer is free again ...
        self.landing = np.full((r, v), -np.inf)  # ... and when it is down
        self.layer_free = np.full((r, len(self.layers)), -np.inf)
        self.returns = np.zeros(r, dtype=np.int64)
        self.joins = np.zeros(r, dtype=np.int64)
        self.airborne_sum = np.zeros(r)
        self.airborne_s = np.zeros(r)  # MAV-seconds in the plan
        self.min_airborne = np.full(r, a, dtype=np.int64)
        self.steps = 0
        self.lowest_landing = np.full(r, np.nan)
        self.lowest_in_plan = self.charge.min(axis=1)

    # ------------------------------------------------------------------ per step
    def observe(self) -> None:
        """Count the MAVs observing at this step."""
        n = self.active.sum(axis=1)
        self.airborne_sum += n
        self.min_airborne = np.minimum(self.min_airborne, n)
        self.steps += 1

    def join(self, planned: np.ndarray, beliefs: np.ndarray, alpha: float) -> np.ndarray:
        """Every spare up by now joins at its entry node (``planned`` changed in place); returns who joined."""
        self.joined[:] = False
        due = ~self.active & (self.ready_at <= self.clock[:, None])
        for r, i in zip(*np.nonzero(due)):  # slot order within a run, as the live GCS joins by sysid
            occupied = planned[r, self.active[r]]
            planned[r, i] = entry_node(self.tree, beliefs[r], alpha, occupied.tolist())
            self.active[r, i] = self.joined[r, i] = True
            self.charge[r, i] = 1.0 - (self.clock[r] - self.launch_at[r, i]) * self.spec.drain
            self.launch_at[r, i] = self.ready_at[r, i] = np.inf
            self.joins[r] += 1
        return self.joined.copy()

    def positions(self, nodes: np.ndarray) -> np.ndarray:
        """(R, A, 3) where each slot's vehicle is now: its hover point, or its pad's layer if it just joined."""
        p = hover_points(self.tree, nodes, self.spec.layer_m)
        return np.where(self.joined[..., None], self.launch_at_pad, p)

    def step_seconds(
        self, transit: TransitModel | None, dt: float, nodes: np.ndarray, planned: np.ndarray
    ) -> np.ndarray:
        """(R,) the step's length: ``dt``, or the lockstep move of the slots in the plan (a joiner from its pad).

        A step with nobody in the plan lasts ``dt`` (mission.step_seconds) under either model: nobody moves or
        observes, and the live GCS would simply wait for a spare."""
        if transit is None:
            return np.full(nodes.shape[0], dt)
        a = self.positions(nodes)
        b = np.where(self.active[..., None], hover_points(self.tree, planned, self.spec.layer_m), a)
        return np.where(self.active.any(axis=1), transit.between(a, b), dt)

    def _deadlines(self, points: np.ndarray, charge: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Seconds until the battery covers only RETURN_FACTOR x the way home and the reserve; the way home."""
        home = return_seconds(self.spec, points, self.pads)
        return (charge - self.spec.reserve) / self.spec.drain - RETURN_FACTOR * home, home

    def leavers(self, planned: np.ndarray, elapsed: np.ndarray) -> np.ndarray:
        """(R, A) the active slots that must leave now: at the step's end, at its next node, too late."""
        end = self.clock + elapsed
        charge = self.charge - elapsed[:, None] * self.spec.drain
        deadline, home = self._deadlines(hover_points(self.tree, planned, self.spec.layer_m), charge)
        # (each trip counted at its way home exactly: here a return takes just that; the live GCS, whose returns
        # take longer than their kinematics, counts RETURN_FACTOR x, so this twin is its optimistic bound)
        _, leave = latest_departures(deadline, home, self.active, self.layer_free - end[:, None])
        return leave

    def depart(self, leave: np.ndarray, nodes: np.ndarray) -> None:
        """The ``leave`` slots go home now from where they are: a return layer (or a wait for one), across,
        land; their slots empty; each landing is a spare again ``swap_s`` later."""
        spec, points = self.spec, self.positions(nodes)
        deadline, _ = self._deadlines(points, self.charge)
        for r in np.flatnonzero(leave.any(axis=1)):
            now = self.clock[r]
            for i in sorted(np.flatnonzero(leave[r]), key=lambda i: deadline[r, i]):
                p = points[r, i]
                k = int(np.argmin(self.layer_free[r]))
                start = max(now, self.layer_free[r, k])
                z = min(float(p[2]), float(self.layers[k]))
                down_s = float(leg_seconds(np.array(p[2] - z), spec.down, spec.accel))
                across = math.hypot(self.pads[i, 0] - p[0], self.pads[i, 1] - p[1])
                release = start + down_s + float(leg_seconds(np.array(across), spec.horizontal, spec.accel))
                down_at = release + z / spec.land
                self.layer_free[r, k] = release
                self.free_at[r, i] = start + down_s
                v = int(np.argmax(self.landing[r] <= now))  # a free record (there are as many as vehicles)
                self.release[r, v], self.landing[r, v] = release, down_at
                landed = self.charge[r, i] - (down_at - now) * spec.drain
                self.lowest_landing[r] = np.fmin(self.lowest_landing[r], landed)
                if math.isfinite(spec.swap_s):
                    self.avail[r, int(np.argmax(np.isinf(self.avail[r])))] = down_at + spec.swap_s
                self.active[r, i] = self.joined[r, i] = False
                self.returns[r] += 1
        self.assign()

    def assign(self) -> None:
        """Empty slots without a spare get the first one with a full battery, in the order they free up: it takes
        off once both are ready, and is up ``climb_s`` later."""
        need = ~self.active & np.isinf(self.launch_at)
        for r in np.flatnonzero(need.any(axis=1) & np.isfinite(self.avail).any(axis=1)):
            for i in sorted(np.flatnonzero(need[r]), key=lambda i: self.free_at[r, i]):
                v = int(np.argmin(self.avail[r]))
                if not math.isfinite(self.avail[r, v]):
                    break
                self.launch_at[r, i] = max(self.free_at[r, i], self.avail[r, v])
                self.ready_at[r, i] = self.launch_at[r, i] + self.climb_s[i]
                self.avail[r, v] = np.inf

    def advance(self, elapsed: np.ndarray) -> None:
        """The step passes: the batteries in the plan drain by its length."""
        self.charge = np.where(self.active, self.charge - elapsed[:, None] * self.spec.drain, self.charge)
        self.airborne_s += self.active.sum(axis=1) * elapsed
        self.clock = self.clock + elapsed
        self.lowest_in_plan = np.minimum(
            self.lowest_in_plan, np.where(self.active, self.charge, np.inf).min(axis=1)
        )

    def result(self) -> ReliefResult:
        return ReliefResult(
            returns=self.returns.copy(),
            joins=self.joins.copy(),
            mean_airborne=self.airborne_sum / max(1, self.steps),
            min_airborne=self.min_airborne.copy(),
            mean_airborne_time=np.divide(
                self.airborne_s, self.clock, out=np.zeros_like(self.clock), where=self.clock > 0
            ),
            lowest_landing=self.lowest_landing.copy(),
            lowest_in_plan=self.lowest_in_plan.copy(),
        )
