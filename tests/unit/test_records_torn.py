"""Records cut anywhere in their last record (what a ``kill -9`` leaves) stay readable.

The files are cut at every byte of their last record; the readers of ``gcs replay``, ``gcs
evaluate`` and pymavlink's tlog reader must read everything before it, and a writer that appends
(a restarted mission) must start on a clean boundary.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as dialect

from gcs.config import load_config
from gcs.evaluate import mission_inputs
from gcs.records import (
    MissionLog,
    TlogWriter,
    jsonl_complete_prefix,
    read_jsonl,
    repair,
    tlog_complete_prefix,
)
from gcs.replay import load_mission
from vehicles.core.config import CONFIG_DIR

pytestmark = pytest.mark.unit

B = 8


def write_mission(path, steps: int = 4) -> None:
    cfg = load_config(CONFIG_DIR / "demo.toml")
    log = MissionLog(path)
    log.record("start", listen=["127.0.0.1", 1], config=cfg.model_dump(mode="json"))
    rng = np.random.default_rng(0)
    for t in range(steps):
        log.record(
            "step",
            step=t,
            vehicle_time=10.0 + 5 * t,
            alpha=0.5,
            sysids=[1, 2, 3],
            nodes=[0, 1, 2],
            next_nodes=[0, 1, 2],
            positions={s: rng.uniform(0, 100, 3) for s in (1, 2, 3)},
            tracks=rng.uniform(0, 360, (B, 2)),
            seen=[True] * B,
            believed_g=0.5,
        )
    log.close()


def frames() -> list[bytes]:
    """Real MAVLink frames of both versions, one signed, as the link records them."""
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    out = [
        bytes(dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav)),
        bytes(dialect.MAVLink_global_position_int_message(1, 2, 3, 4, 5, 6, 7, 8, 9).pack(mav)),
        bytes(dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav, force_mavlink1=True)),
    ]
    signed = dialect.MAVLink(None, srcSystem=2, srcComponent=1)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.link_id = 1
    signed.signing.sign_outgoing = True
    signed.signing.timestamp = 1
    out.append(bytes(dialect.MAVLink_sys_status_message(*([0] * 13)).pack(signed)))
    return out


def test_a_mission_log_cut_anywhere_in_its_last_line_loses_that_line_only(tmp_path):
    whole = tmp_path / "whole.jsonl"
    write_mission(whole)
    data = whole.read_bytes()
    last_start = data.rstrip(b"\n").rfind(b"\n") + 1
    cut = tmp_path / "mission.jsonl"
    for end in range(last_start, len(data)):
        cut.write_bytes(data[:end])
        want = 3 if end < len(data) - 1 else 4  # the line without its newline is still a whole record
        assert len([r for r in read_jsonl(cut) if r["kind"] == "step"]) == want, end
        m = load_mission(cut)  # gcs replay
        assert len(m.steps) == want and m.end is None
        cfg, times = mission_inputs(cut)  # gcs evaluate --mission
        assert cfg is not None and times == [10.0 + 5 * t for t in range(want)]


def test_tlog_cut_anywhere_keeps_every_whole_frame(tmp_path):
    fs = frames()
    whole = tmp_path / "whole.tlog"
    w = TlogWriter(whole)
    for f in fs * 3:
        w.write(f)
    w.close()
    data = whole.read_bytes()
    assert tlog_complete_prefix(data) == len(data)
    bounds = np.cumsum([0] + [8 + len(f) for f in fs * 3])
    cut = tmp_path / "mission.tlog"
    for end in range(bounds[-2], len(data)):
        cut.write_bytes(data[:end])
        assert tlog_complete_prefix(data[:end]) == bounds[-2]
        conn = mavutil.mavlink_connection(str(cut))
        got = []
        while (m := conn.recv_match()) is not None:
            got.append(m.get_type())
        assert len(got) == len(fs) * 3 - 1, end  # every whole frame, the torn one dropped
    for end in range(len(data)):  # and anywhere at all: the prefix is a record boundary
        assert tlog_complete_prefix(data[:end]) in bounds


def test_writers_that_append_cut_the_torn_record_first(tmp_path):
    mission = tmp_path / "mission.jsonl"
    write_mission(mission)
    mission.write_bytes(mission.read_bytes()[:-40])  # torn mid-line
    log = MissionLog(mission, append=True)
    assert log.repaired > 0
    log.record("resumed", step=3)
    log.close()
    lines = mission.read_text().splitlines()
    assert all(json.loads(x) for x in lines)  # no line merged with the torn one
    assert json.loads(lines[-1])["kind"] == "resumed" and len(lines) == 5  # start, 3 whole steps, resumed

    tlog = tmp_path / "mission.tlog"
    fs = frames()
    w = TlogWriter(tlog)
    for f in fs:
        w.write(f)
    w.close()
    tlog.write_bytes(tlog.read_bytes()[:-5])
    w = TlogWriter(tlog, append=True)
    assert w.repaired == 8 + len(fs[-1]) - 5
    w.write(fs[0])
    w.close()
    assert tlog_complete_prefix(tlog.read_bytes()) == tlog.stat().st_size
    conn = mavutil.mavlink_connection(str(tlog))
    n = 0
    while conn.recv_match() is not None:
        n += 1
    assert n == len(fs)  # three old whole frames + the appended one


def test_repair_of_a_whole_file_changes_nothing(tmp_path):
    p = tmp_path / "m.jsonl"
    write_mission(p)
    before = p.read_bytes()
    assert repair(p, jsonl_complete_prefix) == 0 and p.read_bytes() == before
    assert repair(tmp_path / "absent.jsonl", jsonl_complete_prefix) == 0
