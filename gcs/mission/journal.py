"""What a restarted GCS needs to take its mission back: the journal's resume state, written and read.

``mission.jsonl`` is already on disk within a second of every record (:mod:`gcs.records`), so it is
the journal: after every planning step the mission appends one ``state`` record with everything a
``gcs serve --resume`` needs to go on as if it had not stopped:

* the config's hash (:func:`config_hash`; the operators' bridges are left out, they may change),
* the vehicles in slot order (sysid <-> planner slot) and their AUTOPILOT_VERSION uids when known,
* the step just planned (the resumed mission flies the next one), each vehicle's assigned node,
  the vehicle time of that step (the tracker predicts over the real gap, crash included),
* the tracker (means, 2x2 covariance blocks, seen flags, last step each target was detected),
* the planner's random streams (bit-generator states) and running metrics, alpha,
* the running counters of the summary, so the whole mission's summary adds the runs up.

A ``state`` record is written only after its ``step`` record, so the last ``state`` is always a
whole step; a step in flight at the kill is flown again by the resumed mission (it was never
planned).  A torn last line is skipped by :func:`gcs.records.read_jsonl`.  Pure apart from
:func:`load_journal`, which reads the file; pydantic checks every field at this boundary, so a
damaged journal is refused naming the field, never half-restored.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from gcs.records import read_jsonl

JOURNAL = "mission.jsonl"
STATE_KIND = "state"
AIRBORNE = (
    "; a fleet still in the air flies on the failsafe it carries: land it from its RC or another GCS, then"
    " start a new mission"
)
REFUSED = (
    4,
    5,
)  # the exit codes of a run that commanded nothing (gcs.mission.outcome: no vehicles, pre-flight)
HASH_EXCLUDED = (("gcs", "bridges"),)  # the operators' view may change across a restart: not the mission


def config_hash(config: dict[str, Any]) -> str:
    """sha256 of the mission-defining config (a ``Config.model_dump(mode="json")``), canonical JSON."""
    cfg = json.loads(json.dumps(config, default=str))
    for path in HASH_EXCLUDED:
        node = cfg
        for key in path[:-1]:
            node = node.get(key, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            node.pop(path[-1], None)
    return hashlib.sha256(json.dumps(cfg, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def config_differences(old: dict[str, Any], new: dict[str, Any], limit: int = 8) -> list[str]:
    """``key: journal value -> this value`` for the mission-defining keys that differ (bridges left out)."""
    out: list[str] = []

    def walk(a: Any, b: Any, path: str) -> None:
        if path in {".".join(p) for p in HASH_EXCLUDED}:
            return
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                walk(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        elif a != b:
            out.append(f"{path}: {a!r} in the journal, {b!r} now")

    walk(old, new, "")
    return out[:limit] + ([f"... and {len(out) - limit} more"] if len(out) > limit else [])


class TrackerState(BaseModel):
    """The batched tracker of R = 1 (``BatchTracker.mean[0]``, ``cov[0]``, ``seen[0]``) and last sightings."""

    model_config = ConfigDict(extra="forbid")
    mean: list[list[float]]  # (B, 4): x, vx, y, vy
    cov: list[list[float]]  # (B, 3): the 2x2 block (pp, pv, vv) shared by x and y
    seen: list[bool]  # (B,)
    last_seen: list[int]  # (B,) the step of the last detection, -1: never

    @model_validator(mode="after")
    def _shapes(self) -> TrackerState:
        b = len(self.seen)
        if len(self.mean) != b or any(len(r) != 4 for r in self.mean):
            raise ValueError(f"mean must be {b} rows of 4 (x, vx, y, vy)")
        if len(self.cov) != b or any(len(r) != 3 for r in self.cov):
            raise ValueError(f"cov must be {b} rows of 3 (the 2x2 block pp, pv, vv)")
        if len(self.last_seen) != b:
            raise ValueError(f"last_seen must have {b} entries")
        if not all(np.isfinite(v) for r in self.mean + self.cov for v in r):
            raise ValueError("mean and cov must be finite")
        return self


class ResumeState(BaseModel):
    """One ``state`` record: what the mission was when its step ``step`` had been planned."""

    model_config = ConfigDict(extra="forbid")
    config_hash: str
    step: int = Field(ge=0)  # the step just planned; a resumed mission flies step + 1 next
    steps: int = Field(ge=1)  # the mission's total (mission.steps)
    sysids: list[int] = Field(min_length=1)  # slot order: sysids[i] flies slot i
    uids: dict[int, int | None]
    nodes: dict[int, int]  # sysid -> assigned node (where it flies for step + 1)
    out_of_plan: dict[int, str]  # who was out of the plan at that step, and why (for the record)
    vehicle_time: float | None  # the step's observation instant, vehicle seconds
    alpha: float
    tracker: TrackerState
    rng: dict[str, dict[str, Any]]  # "tracker", "planner": numpy bit-generator states
    planner_steps: int = Field(ge=0)
    believed_sum: float
    counters: dict[str, float | int | None]
    relief: dict[int, str] = Field(default_factory=dict)  # sysid -> plan, homing, landing, landed, spare, ...
    slot_of: dict[int, int] = Field(default_factory=dict)  # who holds which slot now (spares that joined)
    drain_per_s: dict[int, float] = Field(default_factory=dict)  # sysid -> battery drain learnt (fraction/s)

    @model_validator(mode="after")
    def _consistent(self) -> ResumeState:
        if len(set(self.sysids)) != len(self.sysids):
            raise ValueError(f"sysids {self.sysids} repeat a sysid")
        if not set(self.nodes) <= set(self.sysids):
            raise ValueError(
                f"nodes name sysids {sorted(self.nodes)}, not all of the mission's {self.sysids}"
            )
        if set(self.rng) != {"tracker", "planner"}:
            raise ValueError(f"rng must hold the 'tracker' and 'planner' streams, not {sorted(self.rng)}")
        return self

    @property
    def slots(self) -> dict[int, int]:
        return dict(self.slot_of) if self.slot_of else {s: i for i, s in enumerate(self.sysids)}

    def record(self) -> dict[str, Any]:
        """The fields of the journal's ``state`` record (``MissionLog.record(STATE_KIND, **this)``)."""
        return self.model_dump(mode="json")


class Journal(BaseModel):
    """What ``--resume`` reads from a log directory: the first run's config, the last whole state, the runs."""

    model_config = ConfigDict(arbitrary_types_allowed=True)
    path: Path
    config: dict[str, Any]
    config_hash: str
    state: ResumeState
    runs: int  # how many ``start`` records (runs of gcs serve) the journal holds
    resumed: int  # how many of them resumed
    ended: (
        dict[str, Any] | None
    )  # the ``end`` record after the last state, if the mission ended (not a refusal)


class JournalError(Exception):
    """The log directory cannot be resumed from; the message says why (and names the field)."""


def load_journal(log_dir: Path) -> Journal:
    """The resume state of ``log_dir/mission.jsonl`` (a torn last line skipped), or :class:`JournalError`."""
    path = Path(log_dir) / JOURNAL
    if not path.is_file():
        raise JournalError(
            f"{path}: no mission journal there (is {log_dir} the --log-dir of a gcs serve mission?)"
        )
    try:
        records = [r for r in read_jsonl(path) if isinstance(r, dict)]
    except (OSError, UnicodeDecodeError) as exc:
        raise JournalError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    starts = [r for r in records if r.get("kind") == "start" and isinstance(r.get("config"), dict)]
    if not starts:
        raise JournalError(f"{path}: not a gcs serve mission journal (no 'start' record with the config)")
    last_state = next(
        (i for i in range(len(records) - 1, -1, -1) if records[i].get("kind") == STATE_KIND), None
    )
    if last_state is None:
        raise JournalError(
            f"{path}: no planning step was journalled (the mission stopped before its first step, "
            "or was flown by a gcs serve without resume states): nothing to resume" + AIRBORNE
        )
    fields = {k: v for k, v in records[last_state].items() if k not in ("kind", "wall", "t")}
    try:
        state = ResumeState.model_validate(fields)
    except ValidationError as exc:
        e = exc.errors()[0]
        where = ".".join(str(x) for x in e["loc"]) or "record"
        raise JournalError(
            f"{path}: the last 'state' record is damaged: {where}: {e['msg']} (a copy of the log directory with "
            "the damaged line removed resumes from the state before it)" + AIRBORNE
        ) from None
    config = starts[0]["config"]
    h = config_hash(config)
    if h != state.config_hash:
        raise JournalError(
            f"{path}: the last 'state' record belongs to config {state.config_hash}, the journal's "
            f"first 'start' record to {h}: two missions in one journal (resume from the log directory of the "
            "mission that flew: each gcs serve writes its own, --log-dir)"
        )
    # A run that refused (exit 4: a vehicle not heard, 5: a check failed) commanded nothing: the mission goes on.
    ended = next(
        (r for r in records[last_state:] if r.get("kind") == "end" and r.get("code") not in REFUSED), None
    )
    return Journal(
        path=path,
        config=config,
        config_hash=h,
        state=state,
        runs=len(starts),
        resumed=sum(1 for r in records if r.get("kind") == "resumed"),
        ended=ended,
    )


def find_resumable(near: Path, sysids: set[int]) -> Path | None:
    """The newest log directory beside ``near`` (its siblings, e.g. ``logs/serve-*``) whose journal can be
    resumed and flew one of ``sysids``: what a GCS restarted without ``--resume`` tells its operator."""
    best: tuple[float, Path] | None = None
    try:
        candidates = [
            d for d in Path(near).parent.iterdir() if d.is_dir() and d.resolve() != Path(near).resolve()
        ]
    except OSError:
        return None
    for d in candidates:
        path = d / JOURNAL
        try:
            j = load_journal(d)
            mtime = path.stat().st_mtime
        except (JournalError, OSError):
            continue
        if j.ended is None and sysids & set(j.state.sysids) and (best is None or mtime > best[0]):
            best = (mtime, d)
    return None if best is None else best[1]
