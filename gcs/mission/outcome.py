"""How a mission ends, as values: exit codes, :class:`Outcome`, and the errors that end it early."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PREARM_CHECK = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK in SYS_STATUS sensor bits
EXIT_OK, EXIT_NOT_DOWN, EXIT_NO_VEHICLES, EXIT_PREFLIGHT, EXIT_FAILED, EXIT_ABORTED = 0, 3, 4, 5, 6, 130


@dataclass
class Outcome:
    code: int
    reason: str
    summary: dict = field(default_factory=dict)


class OperatorRefused(Exception):
    """An operator command that is valid but cannot be done now (the message says why)."""


class MissionAbort(Exception):
    def __init__(self, code: int, reason: str) -> None:
        super().__init__(reason)
        self.code, self.reason = code, reason


@dataclass(frozen=True)
class StepReport:
    """What one planning step decided, for the operators' view (plain values, no references kept)."""

    step: int
    alpha: float
    planner: str
    sysids: list[int]
    nodes: np.ndarray  # (A,) where the step observed
    next_nodes: np.ndarray  # (A,) the plan: where they go next
    next_points: np.ndarray  # (A, 3) the hover points of the plan (slots included)
    beliefs: np.ndarray  # (B, 2)
    velocities: np.ndarray  # (B, 2)
    position_var: np.ndarray  # (B,)
    seen: np.ndarray  # (B,) bool
    believed_g: float  # g_t of this step (believed)
    believed_g_mean: float  # running g so far (believed)
    believed_observed: int
