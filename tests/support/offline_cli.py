"""``gcs experiments`` at tiny sizes, in-process: what the experiments' tests and the workers' tests share."""

from __future__ import annotations

import io
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

from gcs.cli import main as gcs_main
from gcs.config import load_config
from gcs.model.spec import MissionSpec

RUNS, STEPS = 2, 12
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = gcs_main(list(argv))
    return code, out.getvalue(), err.getvalue()


def tiny(name: str, out: Path, *extra: str) -> list[Path]:
    code, stdout, _ = run_cli(
        "experiments",
        name,
        "--runs",
        str(RUNS),
        "--steps",
        str(STEPS),
        "--out",
        str(out),
        "--workers",
        "1",
        *extra,
    )
    assert code == 0
    return [Path(line) for line in stdout.splitlines()]


def spec_for(**overrides) -> MissionSpec:
    return MissionSpec.from_config(load_config(None, overrides))
