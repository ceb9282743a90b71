"""A mission journal written as ``gcs serve`` writes it, for the ``--resume`` tests that need one made to order."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcs.config import Config
from gcs.mission.journal import STATE_KIND, config_hash
from gcs.mission.planning import LivePlanner
from gcs.records import MissionLog


def write_journal(
    log_dir: Path,
    cfg: Config,
    sysids: list[int],
    steps: int,
    seed: int = 1,
    uids: dict[int, int | None] | None = None,
) -> LivePlanner:
    """``log_dir/mission.jsonl``: a start record, then ``steps`` planned steps, each with its ``state``."""
    log_dir.mkdir(parents=True, exist_ok=True)
    dump = cfg.model_dump(mode="json")
    log = MissionLog(log_dir / "mission.jsonl")
    log.record("start", config=dump, config_hash=config_hash(dump))
    planner = LivePlanner(cfg)
    rng = np.random.default_rng(seed)
    nodes = np.zeros(len(sysids), dtype=np.int64)
    for t in range(steps):
        ids = rng.choice(cfg.targets.count, size=3, replace=False)
        detections = {
            int(i): (float(rng.uniform(0, cfg.region.length)), float(rng.uniform(0, cfg.region.width)))
            for i in ids
        }
        nodes = planner.step(nodes, detections, 8.0).nodes
        log.record("step", step=t, sysids=sysids, nodes=nodes)
        log.record(
            STATE_KIND,
            config_hash=config_hash(dump),
            step=t,
            steps=cfg.mission.steps,
            sysids=sysids,
            uids=uids or {s: None for s in sysids},
            nodes={s: int(k) for s, k in zip(sysids, nodes)},
            out_of_plan={},
            vehicle_time=10.0 * t,
            counters={"detections": 3 * (t + 1)},
            **planner.snapshot(),
        )
    log.close()
    return planner
