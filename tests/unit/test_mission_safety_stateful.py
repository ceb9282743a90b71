"""Hypothesis stateful tests of the whole mission logic against a kinematic fake fleet.

The real :class:`~gcs.mission.flight.Mission` -- its tick (facts, modes, the move's state
machine, the safety layer, the separation monitor), its moves, its rejoin rule and its descent --
is driven synchronously on a virtual clock against vehicles that fly straight at their setpoint at
their own speed.  Faults come at random moments: stalls, failsafe mode changes (HOLD, LAND, RTL
climb), lost and found links, overshoots (above the ceiling too), NaN positions, operator pause
and end.  After every rule the invariants are checked on the vehicles' *true* positions.

This is a unit-level test of decisions (no sockets, no asyncio, no processes); the network and
the real emulator are the end-to-end tests' business (``tests/e2e/test_serve_safety_e2e.py``).

Tolerance: a vehicle whose autopilot takes over (mode change, link loss) leaves its checked leg
for at most one tick before the next tick sees its column: ``TOL = 2 * VMAX * DT``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
    run_state_machine_as_test,
)

from gcs.config import load_config
from gcs.fleet.adapters.base import Vehicle
from gcs.fleet.state import Fleet, LinkState, VehicleClock, VehicleState
from gcs.mission.ending import begin_descent
from gcs.mission.flight import Mission
from gcs.mission.modes import obstacle
from gcs.mission.outcome import MissionAbort
from gcs.mission.setpoints import SetpointStreams
from gcs.safety.geometry import leg_distances, obstacle_distances
from vehicles.core.config import CONFIG_DIR

pytestmark = pytest.mark.unit

CFG = load_config(CONFIG_DIR / "demo.toml", {"gcs.step_timeout_s": 20.0})
SEP = CFG.gcs.separation_m
DT = 0.05  # vehicle seconds per tick
VMAX = 4.0  # m/s
TOL = 2 * VMAX * DT
EXAMPLES = int(os.environ.get("SAFETY_STATEFUL_EXAMPLES", "200"))


class FakeVehicle(Vehicle):
    """A multirotor reduced to what the mission's decisions depend on: position, mode, speed, link."""

    name = "fake"

    def __init__(self, state: VehicleState, pos: np.ndarray) -> None:
        super().__init__(state, frame=None)  # type: ignore[arg-type]
        self.pos = np.array(pos, dtype=float)
        self.mode = "hold"
        self.setpoint: np.ndarray | None = None
        self.speed = VMAX
        self.report_nan = False
        self.loss_ticks = 0  # ticks a lost vehicle still follows its last setpoint before holding

    async def arm(self) -> None: ...
    async def disarm(self) -> None: ...
    async def takeoff(self, altitude_m: float) -> None: ...

    async def set_mode(self, mode: str) -> None:
        self.mode = mode

    def goto(self, p) -> bool:
        self.setpoint = np.array(p, dtype=float)
        return True

    def in_offboard(self) -> bool:
        return self.mode == "offboard"

    def mode_name(self) -> str:
        return self.mode

    def fly(self, dt: float) -> None:
        lost = self.state.link is LinkState.LOST
        if lost and self.mode == "offboard":
            self.loss_ticks -= 1
            if self.loss_ticks <= 0:
                self.mode = "hold"  # its offboard-loss failsafe
        if self.mode == "offboard" and self.setpoint is not None:
            goal = self.setpoint
        elif self.mode == "land":
            goal = np.array([self.pos[0], self.pos[1], 0.0])
        elif self.mode == "rtl":  # the climb of RTL, in its column
            goal = np.array([self.pos[0], self.pos[1], CFG.gcs.ceiling_m + 10.0])
        else:
            return
        step = goal - self.pos
        d = float(np.linalg.norm(step))
        if d > 1e-9:
            self.pos = self.pos + step * min(1.0, self.speed * dt / d)
        self.state.landed_state = 1 if self.pos[2] <= 0.05 else 2


@dataclass
class FakeFrame:
    """Region-frame positions straight from the fake fleet (what GLOBAL_POSITION_INT would say)."""

    by_sysid: dict[int, FakeVehicle]

    def position(self, v: VehicleState):
        veh = self.by_sysid[v.sysid]
        if veh.report_nan:
            return (float("nan"), float("nan"), float("nan"))
        return tuple(float(x) for x in veh.pos)


class MissionUnderFaults(RuleBasedStateMachine):
    bypass = False

    @initialize(
        n=st.integers(2, 4), overshoot=st.sampled_from([0.0, 0.0, 25.0, 110.0]), spacing=st.floats(1.0, 8.0)
    )
    def take_off(self, n: int, overshoot: float, spacing: float) -> None:
        """The take-off is over: each vehicle in its spawn column (``spacing`` apart, closer than the
        separation too: only their take-off layers keep them apart), maybe overshot above the ceiling."""
        self.t = 0.0
        cfg = CFG.model_copy(update={"mission": CFG.mission.model_copy(update={"mavs": n})})
        fleet = Fleet(CFG.gcs.link_timeout_s, clock=lambda: self.t)
        vclock = VehicleClock(clock=lambda: self.t, fixed=1.0)
        streams = SetpointStreams(
            CFG.gcs.setpoint_hz, CFG.gcs.setpoint_expiry_s, vclock.wall, clock=lambda: self.t
        )
        self.fakes: dict[int, FakeVehicle] = {}
        for i in range(n):
            s = i + 1
            state = VehicleState(sysid=s, link=LinkState.OK, base_mode=128, landed_state=2)
            fleet.vehicles[s] = state
            z = CFG.gcs.takeoff_altitude_m + i * CFG.gcs.vertical_spacing_m + overshoot  # the take-off, done
            self.fakes[s] = FakeVehicle(state, np.array([180.0 + spacing * i, 10.0, z]))
        self.m = m = Mission(
            cfg,
            fleet,
            FakeFrame(self.fakes),
            lambda st_: self.fakes[st_.sysid],
            streams,
            None,
            vclock,
            clock=lambda: self.t,
        )
        m.commander.bypass = self.bypass
        m.spawn = lambda coro: coro.close()  # side jobs (mode changes) are what the fakes' rules do
        for i, (s, v) in enumerate(sorted(self.fakes.items())):
            m.vehicles.append(v)
            m.slot[s] = i
            streams.add(v)
            m.nodes[s] = 0
        for s, v in self.fakes.items():  # the take-off's end: hold where they are, then offboard
            m.commander.want(s, v.pos)
        m.tick()
        for v in self.fakes.values():
            v.mode = "offboard"
        m.in_plan = set(self.fakes)
        m.flying = True
        self.rng = np.random.default_rng(0)
        self.ended = False
        self.landed = False
        self.worst = np.inf

    # ------------------------------------------------------------ the mission's own sequence
    def _ticks(self, k: int) -> None:
        for _ in range(k):
            self.m.tick()
            self._check_commands()
            self.t += DT
            for v in self.fakes.values():
                v.fly(DT)
            self._check_truth()

    @precondition(lambda self: not self.landed)
    @rule(k=st.integers(1, 30))
    def fly(self, k: int) -> None:
        self._ticks(k)

    @precondition(
        lambda self: not self.ended and not self.m.paused and (self.m.move is None or self.m.move_done)
    )
    @rule(data=st.data())
    def plan_step(self, data) -> None:
        """A planning step's outcome: any nodes the planner may choose (all on one node included)."""
        m = self.m
        m.move = None
        m._rejoin()
        plan = sorted(s for s in m.in_plan if m.alive(s))
        if not plan:
            return self._end()
        same = data.draw(st.booleans())
        nodes = data.draw(st.lists(st.integers(0, m.tree.kappa - 1), min_size=len(plan), max_size=len(plan)))
        if same:
            nodes = [nodes[0]] * len(plan)
        self._step(plan, nodes, data.draw(st.integers(1, 40)))

    def _step(self, plan: list[int], nodes: list[int], ticks: int) -> None:
        """The vehicles ``plan`` begin their move to ``nodes`` and fly ``ticks`` ticks of it."""
        m = self.m
        for s, k in zip(plan, nodes):
            m.nodes[s] = int(k)
        try:
            m.begin_move(m.nodes)
        except MissionAbort:
            return self._end()
        self._ticks(ticks)

    # ------------------------------------------------------------------------- faults
    @rule(i=st.integers(0, 3), ticks=st.integers(1, 400))
    def stall(self, i: int, ticks: int) -> None:
        v = self._fake(i)
        v.speed = 0.0
        self._ticks(min(ticks, 60))
        v.speed = VMAX

    @rule(i=st.integers(0, 3), mode=st.sampled_from(["hold", "land", "rtl"]))
    def failsafe(self, i: int, mode: str) -> None:
        """Its own autopilot takes over.  Not generated: a LAND or RTL straight into a vehicle that
        is already in its column -- no ground station can undo that (docs/concepts/safety.md)."""
        v = self._fake(i)
        if v.mode != "offboard" or not v.state.in_air:
            return
        if mode != "hold":
            col = obstacle(mode, v.pos, CFG.gcs.ceiling_m)
            others = np.array([u.pos for u in self.fakes.values() if u is not v and u.state.in_air]).reshape(
                -1, 3
            )
            if len(others) and obstacle_distances(others, others, col[None]).min() < SEP + TOL:
                return
        v.mode = mode

    @rule(i=st.integers(0, 3), ticks=st.integers(0, 20))
    def lose_link(self, i: int, ticks: int) -> None:
        v = self._fake(i)
        if v.state.link is LinkState.OK:
            # The GCS knows where a vehicle is from its last message before the silence: one tick of telemetry
            # first (an overshoot is a jump in this model; a real one is seen on its way, at 10 Hz).
            self._ticks(1)
            v.state.link = LinkState.LOST
            v.loss_ticks = ticks

    @rule(i=st.integers(0, 3))
    def find_link(self, i: int) -> None:
        self._fake(i).state.link = LinkState.OK

    @rule(i=st.integers(0, 3), dz=st.floats(1.0, 40.0))
    def overshoot(self, i: int, dz: float) -> None:
        """A gust or a bad altitude estimate: up in its own column (only where it hits nobody)."""
        v = self._fake(i)
        if not v.state.in_air or v.state.link is LinkState.LOST:
            return  # unseen, a lost vehicle is assumed to fly on to our last setpoint and hold there
        new = v.pos + np.array([0.0, 0.0, dz])
        others = [u.pos for u in self.fakes.values() if u is not v and u.state.in_air]
        if (
            others
            and leg_distances(np.array([v.pos] + others), np.array([new] + others))[0].min() < SEP + TOL
        ):
            return
        v.pos = new

    @rule(i=st.integers(0, 3))
    def nan_position(self, i: int) -> None:
        v = self._fake(i)
        v.report_nan = True
        self._ticks(1)
        v.report_nan = False

    @precondition(lambda self: not self.ended)
    @rule()
    def operator_pause(self) -> None:
        self.m.paused = True

    @precondition(lambda self: not self.ended and self.m.paused)
    @rule()
    def operator_resume(self) -> None:
        self.m.paused = False

    @precondition(lambda self: not self.ended)
    @rule()
    def operator_end(self) -> None:
        self._end()

    def _end(self) -> None:
        """The ending: the deconflicted descent, flown until done (or its budget), then LAND."""
        m = self.m
        self.ended = True
        m.ending = True
        begin_descent(m)
        for _ in range(int(20 / DT)):  # 20 s: then LAND from where they are, as the mission would
            if m.move is None or m.move_done:
                break
            self._ticks(1)
        m.move = None
        m.commander.release_all()
        for v in self.fakes.values():
            if v.state.in_air and v.state.link is LinkState.OK:
                v.mode = "land"
        self.landed = True

    def _fake(self, i: int) -> FakeVehicle:
        return self.fakes[sorted(self.fakes)[i % len(self.fakes)]]

    # --------------------------------------------------------------------- invariants
    def _check_commands(self) -> None:
        env = self.m.envelope
        for s, p in self.m.commander.sent.items():
            assert np.all(np.isfinite(p)), f"sysid {s}: non-finite setpoint {p}"
            inside = env.contains(p[None]).all()
            assert inside or s in self.m.commander.frozen, (
                f"sysid {s}: setpoint {p} outside the fence/ceiling"
            )

    def _check_truth(self) -> None:
        if self.landed:
            return  # handed to the autopilots' LAND: their vertical descents are theirs
        pts = np.array([v.pos for v in self.fakes.values() if v.state.in_air and v.pos[2] > 0.5])
        if len(pts) > 1:
            d = float(leg_distances(pts, pts).min())
            self.worst = min(self.worst, d)
            assert d >= SEP - TOL, f"two vehicles {d:.2f} m apart (< {SEP} - {TOL})"

    @invariant()
    def monitor_saw_the_truth(self) -> None:
        """What the monitor measured is what the vehicles did (it saw every tick's true positions)."""
        if hasattr(self, "m") and np.isfinite(self.m.monitor.min_separation):
            assert self.m.monitor.min_separation >= SEP - TOL or self.m.monitor.events > 0


SETTINGS = settings(
    max_examples=EXAMPLES, stateful_step_count=20, deadline=None, suppress_health_check=list(HealthCheck)
)


@pytest.fixture(autouse=True)
def _quiet_mission_log():
    """Thousands of holds and brakes are the point here: logging each one would be most of the run."""
    log = logging.getLogger("gcs")
    level = log.level
    log.setLevel(logging.CRITICAL)
    yield
    log.setLevel(level)


def test_mission_logic_keeps_every_invariant_under_random_faults():
    """``SAFETY_STATEFUL_EXAMPLES`` scenarios (200 by default; docs/concepts/safety.md gives a run of thousands)."""
    run_state_machine_as_test(MissionUnderFaults, settings=SETTINGS)


class Bypassed(MissionUnderFaults):
    bypass = True


def test_bypassing_the_safety_layer_breaks_the_invariants():
    """The same machine with the layer replaced by the old per-vehicle clip: hypothesis finds a failure."""
    with pytest.raises(AssertionError):
        run_state_machine_as_test(
            Bypassed, settings=settings(SETTINGS, max_examples=300, phases=[Phase.generate])
        )


def test_a_landing_vehicle_that_then_goes_silent_still_blocks_its_column():
    """The counterexample this machine found: a vehicle's LAND failsafe takes it out of the plan, then
    its link is lost.  Silence does not end its descent: the column below it stays an obstacle for
    the others' legs (it was only the leg to our last setpoint, and a planned vehicle flew under it)."""
    machine = MissionUnderFaults()
    machine.take_off(n=2, overshoot=0.0, spacing=4.0)
    lander = machine._fake(1)
    lander.mode = "land"
    machine.lose_link(i=1, ticks=0)  # one tick heard (it leaves the plan: LAND), then silence
    m = machine.m
    assert lander.sysid not in m.in_plan and not m.alive(lander.sysid)
    below = lander.pos - np.array([0.0, 0.0, lander.pos[2] / 2])
    d = obstacle_distances(below[None], below[None], np.array(m._obstacles()))
    assert d.min() < 1e-6, f"the column below the silent lander is not an obstacle: {m._obstacles()}"
    # and the layer keeps the other vehicle's leg out of it when we ask it to fly there (every tick
    # checks the true separation)
    m.commander.want(machine._fake(0).sysid, below)
    machine._ticks(200)
