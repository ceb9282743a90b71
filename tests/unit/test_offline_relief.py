"""The offline twin of the live relief: batteries, returns and spares in ``gcs simulate``.

The pure model (gcs/model/endurance.py) against the live GCS's formulas; the masked kernel and planner
against the same step with the absent MAV left out; whole missions on the demo field (seeded): a relief that
never acts changes nothing, batteries shorter than the mission bring A down and g with it, spares keep A up,
no return lands below the reserve; then ``gcs simulate``'s flags and ``gcs experiments relief``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main as gcs_main
from gcs.config import load_config, load_live_config
from gcs.model.endurance import RETURN_FACTOR, Relief, latest_departures, relief_spec, return_seconds
from gcs.model.fused import StepConstants, step_runs
from gcs.model.planners import make_planner
from gcs.model.planners.entry import entry_node
from gcs.model.spec import MissionSpec, plan_masked, plan_step, start_nodes
from gcs.model.tracker import BatchTracker
from gcs.montecarlo import Summary
from gcs.offline_mission import BlockDraws, WorldNoise, draw_block, run_batch
from vehicles.core.config import ConfigError
from vehicles.core.randomness import run_streams
from vehicles.core.targets import initial_states

pytestmark = pytest.mark.unit

RUNS = list(range(6))
DEMO = str(Path(__file__).resolve().parents[2] / "config" / "demo.toml")
STEPS = 300  # x 8 s (the demo's mission.step_seconds) = 40 min of simulated time


def spec_of(**vehicle_model: object) -> MissionSpec:
    overrides: dict[str, object] = {"mission.steps": STEPS}
    overrides.update({f"vehicle_model.{k}": v for k, v in vehicle_model.items()})
    return MissionSpec.from_config(load_live_config(None, overrides))


@pytest.fixture(scope="module")
def constant() -> object:
    """The constant-A reference: the demo field, no batteries."""
    return run_batch(spec_of(), RUNS)


# ------------------------------------------------------------------ the live formulas
def test_the_way_home_and_its_factor_are_the_live_gcs_s() -> None:
    from gcs.fleet.speeds import Speeds
    from gcs.mission import relief as live

    cfg = load_live_config(None, {"vehicle_model.endurance_s": 900.0})
    spec = relief_spec(cfg)
    assert spec is not None
    assert RETURN_FACTOR == live.RETURN_FACTOR
    assert spec.return_alt == live.return_altitude(cfg)
    assert spec.reserve == cfg.gcs.battery_reserve  # unset: [gcs] battery_reserve
    speeds = Speeds(spec.horizontal, spec.up, spec.down, spec.accel, spec.land)
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(0, 360, (20, 2)), rng.uniform(0, 120, 20)]).reshape(20, 1, 3)
    pads = spec.pad_array()[:1]
    ours = return_seconds(spec, points, pads)[:, 0]
    want = [live.return_seconds(speeds, p[0], np.array([*pads[0], 0.0]), spec.return_alt) for p in points]
    np.testing.assert_allclose(ours, want, rtol=1e-12)


def test_vehicles_whose_packs_run_down_together_go_in_turn() -> None:
    deadline = np.array([[100.0, 100.0, 100.0], [100.0, 50.0, math.inf]])
    home = np.full((2, 3), 60.0)
    active = np.array([[True, True, True], [True, True, False]])
    free = np.zeros((2, 2))
    starts, leave = latest_departures(deadline, home, active, free)
    # equal deadlines, two layers: two may leave at their limit (one each), the third a way home before
    assert sorted(starts[0]) == [40.0, 100.0, 100.0] and not leave.any()
    # far apart: each at its own deadline; an absent slot is nobody's turn
    assert starts[1].tolist() == [100.0, 50.0, math.inf]
    # one layer: each a way home before the next
    starts, _ = latest_departures(deadline, home, active, np.zeros((2, 1)))
    assert sorted(starts[0]) == [-20.0, 40.0, 100.0]


def test_a_return_under_way_does_not_pull_the_others_after_it() -> None:
    """One layer, taken for 60 s by a return; the next two may leave at 60 and 120: neither goes now."""
    deadline, home, active = np.array([[120.0, 120.0]]), np.full((1, 2), 60.0), np.ones((1, 2), dtype=bool)
    starts, leave = latest_departures(deadline, home, active, np.array([[60.0]]))
    assert sorted(starts[0]) == [60.0, 120.0] and not leave.any()
    # ... but when the layer is taken for longer than the first can wait, it goes now and waits out of the plan
    starts, leave = latest_departures(deadline, home, active, np.array([[90.0]]))
    assert leave[0].all()  # (the second cannot make it either: it queues behind the first)
    # and one whose latest departure has come goes
    _, leave = latest_departures(np.array([[0.0, 500.0]]), home, active, np.zeros((1, 1)))
    assert leave[0].tolist() == [True, False]


def test_a_battery_that_cannot_fly_out_and_back_is_refused_with_the_numbers() -> None:
    with pytest.raises(ConfigError, match=r"endurance_s = 600 .*--battery-minutes.*node 0.*to get home"):
        MissionSpec.from_config(
            load_config(None, {"vehicle_model.endurance_s": 600.0})
        )  # the paper's 4 km field
    with pytest.raises(ConfigError, match="spares = 2 needs endurance_s"):
        load_live_config(None, {"vehicle_model.spares": 2})


def test_a_ready_spare_joins_at_the_entry_node_with_the_battery_its_climb_left() -> None:
    spec = spec_of(endurance_s=600.0, spares=1)
    assert spec.relief is not None
    nodes = np.array([[0, 1, 2]])
    relief = Relief(spec.relief, spec.tree, nodes)
    relief.active[0, 1] = False
    relief.launch_at[0, 1], relief.ready_at[0, 1] = 10.0, 20.0
    relief.clock[:] = 30.0
    beliefs = np.array([[[300.0, 300.0], [310.0, 320.0], [20.0, 30.0]]])
    planned = nodes.copy()
    joined = relief.join(planned, beliefs, spec.alpha)
    assert joined.tolist() == [[False, True, False]] and relief.joins[0] == 1
    assert planned[0, 1] == entry_node(spec.tree, beliefs[0], spec.alpha, [0, 2])
    assert relief.charge[0, 1] == pytest.approx(1.0 - 20.0 / 600.0)


# ------------------------------------------------------------------ an empty slot is no MAV at all
def _one_step_state(spec: MissionSpec, runs: list[int]) -> tuple:
    streams = [run_streams(spec.seed, i) for i in runs]
    r, b = len(runs), spec.targets.count
    targets = np.stack([initial_states(spec.targets, s.world) for s in streams])
    nodes = np.stack([start_nodes(spec, s.start) for s in streams])
    buffers = BlockDraws.allocate(r, spec, 4)
    draws = draw_block(streams, spec, 4, np.ones(r, bool), buffers, WorldNoise.allocate(r, spec), 0)
    return targets, nodes, BatchTracker(spec.tracker, r, b, spec.tree.length, spec.tree.width), draws


def test_an_absent_mav_neither_observes_nor_changes_the_others_plans() -> None:
    cfg = load_live_config(None, {"mission.steps": 4, "sensor.miss_probability": 0.3})
    spec = MissionSpec.from_config(cfg)
    targets, _, tracker, draws = _one_step_state(spec, [0, 1, 2])
    nodes = np.array(
        [[1, 0, 7], [0, 2, 9], [0, 0, 3]]
    )  # the root sees every target: an absent one there shows
    c = StepConstants.build(
        spec.tree,
        spec.sensor,
        spec.mavs,
        spec.targets.process_noise,
        spec.dt,
        spec.tracker.dt,
        spec.tracker.process_noise,
        spec.tracker.measurement_noise,
        spec.tracker.initial_position_var,
        spec.tracker.initial_velocity_var,
    )
    active = np.array([[True, False, True], [True, True, True], [False, False, False]])
    outs = []
    for masked in (True, False):
        t, tr = (
            targets.copy(),
            BatchTracker(spec.tracker, 3, spec.targets.count, spec.tree.length, spec.tree.width),
        )
        sums = [np.zeros(3), np.zeros(3), np.zeros(3), np.zeros((3, spec.tree.eps), dtype=np.int64)]
        best, beliefs = np.zeros((3, spec.targets.count), np.int64), np.empty((3, spec.targets.count, 2))
        leaves = np.empty((2, 3, spec.targets.count), np.int64)
        if masked:
            step_runs(
                c,
                t,
                nodes,
                tr.mean,
                tr.cov,
                tr.seen,
                False,
                draws,
                0,
                *sums,
                best,
                beliefs,
                leaves,
                active=active,
            )
        else:  # each run alone with only its present MAVs (a run of none observes nothing)
            for r in range(3):
                keep = nodes[r : r + 1, active[r]]
                sub = {
                    k: (v[r : r + 1] if isinstance(v, np.ndarray) and v.ndim > 1 else v)
                    for k, v in draws.items()
                }
                if keep.shape[1] == 0:
                    continue
                parts = [x[r : r + 1] for x in sums]
                step_runs(
                    c,
                    t[r : r + 1],
                    keep,
                    tr.mean[r : r + 1],
                    tr.cov[r : r + 1],
                    tr.seen[r : r + 1],
                    False,
                    sub,
                    0,
                    *parts,
                    best[r : r + 1],
                    beliefs[r : r + 1],
                    leaves[:, r : r + 1],
                )
                for x, part in zip(sums, parts):
                    x[r : r + 1] = part
        outs.append((sums, best, tr.mean.copy(), tr.seen.copy()))
    (s1, b1, m1, seen1), (s2, b2, m2, seen2) = outs
    for x, y in zip(s1, s2):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(b1[:2], b2[:2])
    np.testing.assert_array_equal(m1[seen1], m2[seen2])
    assert s1[0][2] == 0.0 and s1[2][2] == 0.0  # nobody up: nothing observed, nothing spent
    assert (
        s1[0][1] == spec.targets.count and s1[2][0] < s1[2][1]
    )  # run 1 (the root up) sees all; run 0 costs less

    planner = make_planner(spec.planner)
    beliefs = np.random.default_rng(1).uniform(0, 360, (3, spec.targets.count, 2))
    random = np.random.default_rng(2).uniform(size=(3, spec.mavs))
    planned = plan_masked(
        planner,
        spec.tree,
        spec.alpha,
        nodes,
        beliefs,
        tracker.mean,
        tracker.seen,
        random,
        spec.dt,
        None,
        active,
    )
    alone = plan_step(
        planner,
        spec.tree,
        spec.alpha,
        nodes[:1][:, [0, 2]],
        beliefs[:1],
        tracker.mean[:1],
        tracker.seen[:1],
        random[:1][:, [0, 2]],
        spec.dt,
    )
    np.testing.assert_array_equal(planned[0, [0, 2]], alone[0])
    assert planned[0, 1] == nodes[0, 1] and (planned[2] == nodes[2]).all()  # the absent keep their nodes


# ------------------------------------------------------------------ whole missions
def test_without_batteries_nothing_changes_and_a_relief_that_never_acts_changes_nothing(constant) -> None:
    assert spec_of().relief is None and constant.relief is None
    assert "battery_returns" not in Summary(spec_of(), constant).as_dict()
    never = run_batch(spec_of(endurance_s=36_000.0, spares=2), RUNS)  # 10 h batteries, a 40 min mission
    for field in ("g", "upsilon", "psi", "cost", "depth_counts", "mean_step_s"):
        np.testing.assert_array_equal(getattr(never, field), getattr(constant, field))
    assert never.relief is not None
    assert (never.relief.returns == 0).all() and (never.relief.mean_airborne == 3).all()
    transit = {"mission.steps": 60, "vehicle_model.kind": "transit"}
    a = run_batch(MissionSpec.from_config(load_live_config(None, transit)), [0, 1])
    b = run_batch(
        MissionSpec.from_config(load_live_config(None, {**transit, "vehicle_model.endurance_s": 36_000.0})),
        [0, 1],
    )
    np.testing.assert_array_equal(a.g, b.g)
    np.testing.assert_array_equal(a.mean_step_s, b.mean_step_s)  # the same moves, the same step lengths


def test_short_batteries_without_spares_bring_a_down_and_g_with_it(constant) -> None:
    result = run_batch(spec_of(endurance_s=600.0, swap_s=math.inf), RUNS)  # 10 min, never swapped
    rel = result.relief
    assert rel is not None
    assert (rel.returns == 3).all() and (rel.joins == 0).all()  # each goes home once, nobody comes back
    assert (rel.min_airborne == 0).all() and (rel.mean_airborne < 1.0).all()
    assert (result.g < constant.g).all()  # paired: the same seeds, the same tracks
    swapped = run_batch(spec_of(endurance_s=600.0), RUNS)  # swapped packs come back: better, still below
    assert (result.g < swapped.g).all() and (swapped.g < constant.g).all()
    assert (swapped.relief.joins > 0).all() and (swapped.relief.mean_airborne > rel.mean_airborne).all()


def test_enough_spares_keep_a_near_its_full_size() -> None:
    spares = run_batch(spec_of(endurance_s=2400.0, spares=3), RUNS).relief
    none = run_batch(spec_of(endurance_s=2400.0, spares=0, swap_s=math.inf), RUNS).relief
    assert spares is not None and none is not None
    assert (spares.returns > 0).all() and (spares.joins == spares.returns).all()
    assert (spares.mean_airborne >= 0.9 * 3).all()
    assert (spares.mean_airborne > none.mean_airborne + 0.3).all()
    assert (spares.mean_airborne_time >= 0.9 * 3).all() and (spares.mean_airborne_time <= 3 + 1e-9).all()


@pytest.mark.parametrize(
    "kind, minutes, spares", [("instant", 10, 0), ("instant", 20, 3), ("transit", 10, 1), ("transit", 15, 2)]
)
def test_no_return_lands_below_the_reserve(kind: str, minutes: int, spares: int) -> None:
    spec = MissionSpec.from_config(
        load_live_config(
            None,
            {
                "mission.steps": STEPS,
                "vehicle_model.kind": kind,
                "vehicle_model.endurance_s": 60.0 * minutes,
                "vehicle_model.spares": spares,
            },
        )
    )
    assert spec.relief is not None
    rel = run_batch(spec, RUNS).relief
    assert rel is not None and (rel.returns > 0).all()
    assert np.nanmin(rel.lowest_landing) >= spec.relief.reserve - 0.05
    assert rel.lowest_in_plan.min() >= spec.relief.reserve  # in the plan, always more than the reserve


def test_a_run_with_relief_does_not_depend_on_its_batch() -> None:
    spec = MissionSpec.from_config(
        load_live_config(
            None,
            {
                "mission.steps": 120,
                "vehicle_model.kind": "transit",
                "vehicle_model.endurance_s": 600.0,
                "vehicle_model.spares": 1,
            },
        )
    )
    together = run_batch(spec, [0, 1, 2, 3])
    alone = run_batch(spec, [2])
    assert together.g[2] == alone.g[0] and together.relief.returns[2] == alone.relief.returns[0]
    assert together.relief.mean_airborne[2] == alone.relief.mean_airborne[0]


# ------------------------------------------------------------------ the command lines
def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = gcs_main(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_gcs_simulate_takes_the_relief_flags_and_reports_the_relief() -> None:
    code, out, _ = run_cli(
        "simulate",
        "--json",
        "--config",
        DEMO,
        "--steps",
        "200",
        "--runs",
        "2",
        "--battery-minutes",
        "10",
        "--spares",
        "1",
        "--swap-seconds",
        "60",
        "--battery-reserve",
        "0.3",
    )
    assert code == 0
    s = json.loads(out)
    assert s["relief"] == {"battery_endurance_s": 600.0, "spares": 1, "swap_s": 60.0, "battery_reserve": 0.3}
    assert s["battery_returns"] > 0 and s["joins"] > 0
    assert 0 <= s["min_airborne"] <= s["mean_airborne"] < 3 and 0 < s["mean_airborne_time"] < 3
    assert s["lowest_battery_landed"] >= 0.25
    code, out, _ = run_cli(
        "simulate",
        "--config",
        DEMO,
        "--steps",
        "50",
        "--runs",
        "1",
        "--battery-minutes",
        "10",
        "--swap-seconds",
        "inf",
    )
    assert code == 0 and "relief: battery 10 min, 0 spare(s), never swapped" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--battery-minutes", "0"],
            "--battery-minutes = 0: the hover endurance on a full battery must be a positive",
        ),
        (["--battery-minutes", "10", "--spares", "-1"], "--spares: vehicle_model.spares = -1"),
        (["--battery-minutes", "10", "--swap-seconds", "-5"], "--swap-seconds: vehicle_model.swap_s = -5.0"),
        (
            ["--battery-minutes", "10", "--battery-reserve", "1.5"],
            "--battery-reserve: vehicle_model.reserve = 1.5",
        ),
        (["--spares", "2"], "spares = 2 needs endurance_s (--battery-minutes)"),
        (["--battery-minutes", "1"], "a full battery less the reserve 25% lasts 45 s"),
    ],
)
def test_a_bad_relief_value_is_refused_in_one_line(argv: list[str], message: str) -> None:
    code, out, err = run_cli("simulate", "--config", DEMO, "--steps", "5", "--runs", "1", *argv)
    assert code == 2 and out == ""
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_gcs_experiments_relief_writes_its_rows_figure_and_table(tmp_path: Path) -> None:
    code, out, _ = run_cli(
        "experiments", "relief", "--runs", "2", "--steps", "40", "--out", str(tmp_path), "--workers", "1"
    )
    assert code == 0
    assert {Path(p).name for p in out.splitlines()} == {"relief.csv", "relief.png", "relief.md"}
    with open(tmp_path / "relief.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 13 * 2  # the constant-A reference + 3 endurances x 4 spare counts, 2 runs each
    with_batteries = [r for r in rows if r["battery_endurance_s"]]
    assert {r["spares"] for r in with_batteries} == {"0", "1", "2", "3"}
    assert {r["vehicle_model"] for r in rows} == {"transit"}
    assert all(0.0 <= float(r["mean_airborne"]) <= 3.0 for r in with_batteries)
    assert all(0.0 < float(r["mean_airborne_time"]) <= 3.0 + 1e-9 for r in with_batteries)
    assert (tmp_path / "relief.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (tmp_path / "relief.md").read_text()
    assert text.startswith("# relief:") and "g − g(A constant)" in text and "±" in text
