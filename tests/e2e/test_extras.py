"""The optional extras: the core runs without them, and a command that needs one says which.

The commands run as real processes in which every optional module is made unimportable (``None``
in ``sys.modules``, which is what Python does for a module that is absent), so this checks what a
researcher who installed only the core gets, without a second virtualenv.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from vehicles.extras import EXTRA_OF, PACKAGE

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
OPTIONAL = sorted(EXTRA_OF)
DEADLINE_S = 120  # a cold numba compile of the planner on a busy 2-core machine takes a few seconds


def run_without_extras(module: str, *args: str, absent: list[str] = OPTIONAL) -> subprocess.CompletedProcess:
    code = (
        f"import sys\nfor m in {absent!r}: sys.modules[m] = None\n"
        f"from {module} import main\nsys.exit(main({list(args)!r}))"
    )
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=DEADLINE_S,
        cwd=ROOT,
        check=False,
    )


def test_the_core_simulates_without_any_extra():
    done = run_without_extras("gcs.cli", "simulate", "--steps", "5", "--runs", "1", "--json")
    assert done.returncode == 0, done.stderr
    assert 0 <= json.loads(done.stdout)["g"] <= 1


@pytest.mark.parametrize(
    ("module", "args", "extra"),
    [
        ("gcs.cli", ("serve", "--udp", "0"), "live"),
        ("gcs.cli", ("experiments", "fig5", "--runs", "1", "--steps", "5", "--out", "unused"), "experiments"),
        ("sim_vehicles.cli", ("spawn", "--count", "1"), "live"),
    ],
)
def test_a_command_that_needs_an_extra_names_it(module, args, extra):
    done = run_without_extras(module, *args)
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert f"pip install '{PACKAGE}[{extra}]'" in lines[0], lines[0]


def test_the_operators_view_without_its_extra_names_it(tmp_path):
    """[live] installed, [operators] not: serve starts, and stops at the bridge saying what is missing."""
    operators = [m for m, extra in EXTRA_OF.items() if extra == "operators"]
    done = run_without_extras(
        "gcs.cli",
        "serve",
        "--udp",
        "0",
        "--mqtt",
        "mqtt://127.0.0.1:1",
        "--log-dir",
        str(tmp_path),
        absent=operators,
    )
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert f"pip install '{PACKAGE}[operators]'" in done.stderr and "Traceback" not in done.stderr


def test_every_optional_module_has_its_extra_and_the_tests_pull_them_all():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    named = {e for v in EXTRA_OF.values() for e in ((v,) if isinstance(v, str) else v)}
    assert named <= set(extras)
    assert project["name"] == PACKAGE
    assert f"{PACKAGE}[live,operators,experiments]" in extras["all"]
    assert f"{PACKAGE}[all]" in extras["test"]  # what `make test` and `make demo` install: everything
    core = " ".join(project["dependencies"])
    assert not any(
        name in core for name in ("pymavlink", "mavsdk", "aiomqtt", "aiohttp", "matplotlib", "dask")
    )
