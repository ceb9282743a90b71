"""The journal's resume state: written by a mission, read back by ``--resume`` -- torn last line included.

A planner that flies a few steps is journalled (``state`` records through :class:`MissionLog`, as
``gcs serve`` writes them); the journal is cut at every byte of its last line; whatever is left
loads the last *whole* state, and a planner restored from it plans the next step exactly as the
original planner does (tracker, random streams and running metrics restored).  Damaged or foreign
journals are refused naming the reason.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from resume_harness import write_journal

from gcs.config import load_config
from gcs.mission.journal import (
    JournalError,
    ResumeState,
    config_differences,
    config_hash,
    load_journal,
)
from gcs.mission.planning import LivePlanner
from gcs.records import MissionLog
from vehicles.core.config import LIVE_DEFAULT_CONFIG

pytestmark = pytest.mark.unit

SYSIDS = [3, 1, 2]  # slot order is the journal's, not sorted


def _fly(planner: LivePlanner, cfg, steps: int, seed: int) -> list[np.ndarray]:
    """``steps`` more planning steps with seeded detections; the plans."""
    rng = np.random.default_rng(seed)
    nodes = np.zeros(len(SYSIDS), dtype=np.int64)
    out = []
    for _ in range(steps):
        ids = rng.choice(cfg.targets.count, size=3, replace=False)
        nodes = planner.step(
            nodes, {int(i): (float(rng.uniform(0, 360)), float(rng.uniform(0, 360))) for i in ids}, 8.0
        ).nodes
        out.append(nodes.copy())
    return out


def _journal(tmp_path, cfg, steps: int = 3) -> tuple:
    planner = write_journal(tmp_path, cfg, SYSIDS, steps, uids={3: 0xABC, 1: None, 2: 7})
    return planner, tmp_path / "mission.jsonl"


def test_a_restored_planner_plans_exactly_as_the_one_that_was_journalled(tmp_path):
    cfg = load_config(LIVE_DEFAULT_CONFIG)
    original, _ = _journal(tmp_path, cfg)
    j = load_journal(tmp_path)
    assert j.state.step == 2 and j.state.sysids == SYSIDS and j.state.slots == {3: 0, 1: 1, 2: 2}
    assert j.state.uids == {3: 0xABC, 1: None, 2: 7} and j.runs == 1 and j.ended is None
    restored = LivePlanner(cfg)
    restored.restore(
        j.state.tracker.model_dump(), j.state.rng, j.state.planner_steps, j.state.believed_sum, j.state.alpha
    )
    np.testing.assert_array_equal(restored.tracker.mean, original.tracker.mean)
    np.testing.assert_array_equal(restored.tracker.cov, original.tracker.cov)
    np.testing.assert_array_equal(restored.tracker.seen, original.tracker.seen)
    np.testing.assert_array_equal(restored.last_seen, original.last_seen)
    assert restored.steps == original.steps == 3 and restored.believed_g_mean == original.believed_g_mean
    nodes = np.array([j.state.nodes[s] for s in SYSIDS], dtype=np.int64)
    # the next three steps, from the same detections: the same plans, beliefs and metrics
    a, b = _fly(original, cfg, 3, seed=9), _fly(restored, cfg, 3, seed=9)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(restored.tracker.mean, original.tracker.mean)
    assert restored.believed_g_mean == original.believed_g_mean
    assert nodes.shape == (3,)


def test_a_torn_last_line_loses_at_most_the_last_state(tmp_path):
    cfg = load_config(LIVE_DEFAULT_CONFIG)
    _journal(tmp_path, cfg)
    path = tmp_path / "mission.jsonl"
    data = path.read_bytes()
    last_line = data.rstrip(b"\n").rfind(b"\n") + 1
    whole = load_journal(tmp_path).state
    for cut in range(last_line, len(data)):  # every byte of the last (state) record
        path.write_bytes(data[:cut])
        state = load_journal(tmp_path).state
        expected = (
            whole.step - 1 if cut < len(data) - 1 else whole.step
        )  # only the newline missing: still whole
        assert state.step == expected, cut
    # and a writer that appends (the resumed run) cuts the torn line off first
    path.write_bytes(data[:-5])
    log = MissionLog(path, append=True)
    log.record("resumed", step=2)
    log.close()
    assert log.repaired > 0
    kinds = [json.loads(line)["kind"] for line in path.read_text().splitlines()]
    assert kinds[-2:] == ["step", "resumed"]


def test_the_config_hash_ignores_the_operators_view_and_names_what_differs():
    cfg = load_config(LIVE_DEFAULT_CONFIG).model_dump(mode="json")
    other = json.loads(json.dumps(cfg))
    other["gcs"]["bridges"]["mqtt_prefix"] = "elsewhere"
    assert config_hash(other) == config_hash(cfg)
    other["mission"]["steps"] = 99
    other["planner"]["alpha"] = 0.1
    assert config_hash(other) != config_hash(cfg)
    diff = config_differences(cfg, other)
    assert diff == ["mission.steps: 8 in the journal, 99 now", "planner.alpha: 0.5 in the journal, 0.1 now"]


def test_the_journals_config_survives_its_round_trip_through_the_schema():
    """--resume without --config flies the journal's config: re-validated, it must hash the same."""
    from gcs.config import Config

    dump = load_config(LIVE_DEFAULT_CONFIG).model_dump(mode="json")
    assert config_hash(Config.model_validate(dump).model_dump(mode="json")) == config_hash(dump)


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (lambda p: None, "no mission journal there"),
        (lambda p: p.write_text('{"kind": "phase"}\n'), "no 'start' record"),
        (
            lambda p: p.write_text(json.dumps({"kind": "start", "config": {}}) + "\n"),
            "no planning step was journalled",
        ),
    ],
)
def test_a_log_dir_without_a_usable_journal_is_refused_saying_why(tmp_path, make, says):
    make(tmp_path / "mission.jsonl")
    with pytest.raises(JournalError, match=says):
        load_journal(tmp_path)


def test_a_damaged_state_record_is_refused_naming_the_field(tmp_path):
    cfg = load_config(LIVE_DEFAULT_CONFIG)
    _journal(tmp_path, cfg)
    path = tmp_path / "mission.jsonl"
    lines = path.read_text().splitlines()
    rec = json.loads(lines[-1])
    rec["tracker"]["cov"] = rec["tracker"]["cov"][:-1]
    path.write_text("\n".join(lines[:-1] + [json.dumps(rec)]) + "\n")
    with pytest.raises(JournalError, match=r"damaged: tracker: .*cov must be 8 rows"):
        load_journal(tmp_path)
    rec["tracker"] = json.loads(lines[-1])["tracker"]
    rec["config_hash"] = "0" * 16
    path.write_text("\n".join(lines[:-1] + [json.dumps(rec)]) + "\n")
    with pytest.raises(JournalError, match="two missions in one journal"):
        load_journal(tmp_path)


def test_an_ended_mission_is_said_so_but_a_refused_resume_does_not_end_it(tmp_path):
    cfg = load_config(LIVE_DEFAULT_CONFIG)
    _journal(tmp_path, cfg)
    with open(
        tmp_path / "mission.jsonl", "a"
    ) as fh:  # a --resume that found a vehicle missing: try again later
        fh.write(json.dumps({"kind": "start", "config": cfg.model_dump(mode="json")}) + "\n")
        fh.write(json.dumps({"kind": "end", "code": 4, "reason": "resume refused: sysid 3 not heard"}) + "\n")
    j = load_journal(tmp_path)
    assert j.ended is None and j.runs == 2 and j.state.step == 2
    with open(tmp_path / "mission.jsonl", "a") as fh:
        fh.write(json.dumps({"kind": "end", "code": 0, "reason": "all vehicles down and disarmed"}) + "\n")
    assert load_journal(tmp_path).ended["code"] == 0


def test_a_state_names_nodes_only_of_its_vehicles():
    cfg = load_config(LIVE_DEFAULT_CONFIG)
    snap = LivePlanner(cfg).snapshot()
    base = dict(
        config_hash="x",
        step=0,
        steps=8,
        sysids=[1, 2],
        uids={},
        nodes={1: 0, 2: 0},
        out_of_plan={},
        vehicle_time=None,
        counters={},
        **snap,
    )
    ResumeState.model_validate(base)
    ResumeState.model_validate({**base, "nodes": {1: 0}})  # sysid 2 a spare on the ground: no node yet
    with pytest.raises(ValueError, match="nodes name sysids"):
        ResumeState.model_validate({**base, "nodes": {1: 0, 3: 0}})
    with pytest.raises(ValueError, match="repeat a sysid"):
        ResumeState.model_validate({**base, "sysids": [1, 1], "nodes": {1: 0}})


class _Vehicle:
    """The two things :func:`sort_out` asks a vehicle: its state (a real VehicleState) and whether it follows us."""

    def __init__(self, sysid: int, landed_state: int, armed: bool, mode: str) -> None:
        from gcs.fleet.state import MAV_MODE_FLAG_SAFETY_ARMED, VehicleState

        self.sysid, self.mode = sysid, mode
        self.state = VehicleState(sysid)
        self.state.landed_state = landed_state
        self.state.base_mode = MAV_MODE_FLAG_SAFETY_ARMED if armed else 0

    def in_offboard(self) -> bool:
        return self.mode == "offboard"

    def mode_name(self) -> str:
        return self.mode


def test_who_is_taken_back_follows_what_each_autopilot_says_now():
    from types import SimpleNamespace

    from gcs.mission.resume import sort_out
    from gcs.mission.tick import SafetyTick

    vehicles = [
        _Vehicle(1, 2, True, "hold"),
        _Vehicle(2, 2, True, "offboard"),
        _Vehicle(3, 2, True, "rtl"),
        _Vehicle(4, 4, True, "land"),
        _Vehicle(5, 1, False, "hold"),
        _Vehicle(6, 1, True, "hold"),
        _Vehicle(7, 2, True, "brake"),
    ]
    m = SimpleNamespace(vehicles=vehicles)
    m.flight_mode = lambda v: SafetyTick.flight_mode(m, v)
    back, out = sort_out(m)
    assert back == [1, 2, 7]  # holding (its offboard-loss failsafe) or still following: taken back
    assert "rtl: the autopilot took over" in out[3] and "land: the autopilot took over" in out[4]
    assert "landed while the GCS was away): not re-armed" in out[5]
    assert "armed: not taken off again" in out[6]
