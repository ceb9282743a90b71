"""Collection: every test belongs to a layer (unit, integration, e2e, browser), and the longest files go first.

Why the layers: `make test-fast` selects the unit layer with ``-m unit``, and docs/dev/testing.md says what each
layer proves; a module without its ``pytestmark`` would silently fall out of that picture, so collection
refuses it with the test's name.  (A test may add ``browser`` to its module's layer when it also
drives Chromium.)

Why the order: `make test` hands whole files to four workers (``--dist loadfile``) in collection order
(``--no-loadscope-reorder``; xdist's own reorder puts the files with the most tests first, i.e. the
quick unit files, and left the two-minute flights for the end, one worker finishing them alone).  The
longest files first, then the rest as collected, is the classic longest-processing-time schedule: the
suite ends when its total work is done, not when the last long file started late is.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# The layers are folders (tests/unit, integration, e2e, browser, sitl); what they share -- harnesses, peers,
# brokers, the SITL's harness, data -- is in tests/support, imported by its module name from any of them.
sys.path.insert(0, str(Path(__file__).resolve().parent / "support"))

# Every property test's outcome is fixed: the examples are derived from the test itself (derandomize),
# not drawn afresh each run, and no example database carries one run's finds into the next.  A search
# for new counterexamples is a choice: HYPOTHESIS_PROFILE=explore draws at random (and prints the seed).
settings.register_profile("fixed", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))

LAYERS = ("unit", "integration", "e2e", "browser", "sitl")

# The suite starts some hundreds of Python processes (every `gcs` and `sim_vehicles` a test runs); where the
# environment says PYTHONDONTWRITEBYTECODE, each of them compiled the project's modules from source again
# (a fifth of a second apiece).  The suite lets them keep their bytecode, in the __pycache__ folders that
# numba's cache shares and git ignores.
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False

# The compiled kernels (planners, tracker, the safety geometry, the offline step) are compiled once, here,
# before the workers start: on a fresh clone their numba cache is empty, and every process that reached one
# before the first had written it compiled it again (five CPU seconds apiece, a dozen processes at once).
WARM_UP = """
import contextlib, io
import numpy as np
from gcs.cli import main
from gcs.config import load_config
from gcs.model.planners import PLANNERS
from gcs.serve_links import warm_up
from vehicles.core.config import LIVE_DEFAULT_CONFIG
from vehicles.core.randomness import COMPILED_FILL_FROM, fill_standard_normal, fill_uniform

warm_up(load_config(LIVE_DEFAULT_CONFIG))  # what `gcs serve` compiles before its links open
rng = np.random.default_rng(0)  # the core's compiled fills of large arrays (the emulator's, big simulations)
fill_uniform(rng, np.empty(COMPILED_FILL_FROM))
fill_standard_normal(rng, np.empty(COMPILED_FILL_FROM))
for name in sorted(PLANNERS):  # and every planner's offline step
    with contextlib.redirect_stdout(io.StringIO()):
        main(["simulate", "--planner", name, "--runs", "1", "--steps", "2", "--mavs", "3", "--workers", "1", "--json"])
"""

# Seconds a whole file took in one `make test` under load; only their order matters, and a
# file missing here only starts later.  Re-measure with `--durations=0` when a long file is added.
LONGEST_FILES = {
    "test_relief_e2e.py": 135,
    "test_relief_resume_e2e.py": 145,
    "test_openworld_e2e.py": 155,
    "test_sitl_faults_e2e.py": 150,
    "test_sitl_camera_e2e.py": 145,
    "test_faults_e2e.py": 115,
    "test_serve_safety_e2e.py": 97,
    "test_openworld_realtime_e2e.py": 95,
    "test_headline.py": 95,
    "test_resume_e2e.py": 88,
    "test_sitl_battery_e2e.py": 86,
    "test_sitl_forwarder_e2e.py": 79,
    "test_serve_failures.py": 73,
    "test_radio_links.py": 70,
    "test_operators_e2e.py": 52,
    "test_onboard_limits_e2e.py": 51,
    "test_mission_safety_stateful.py": 46,
    "test_sitl_legacy_e2e.py": 46,
    "test_emulator_ardupilot.py": 43,
    "test_signing_e2e.py": 42,
    "test_emulator_battery.py": 35,
    "test_fuzz_e2e.py": 25,
    "test_operators_security_cli.py": 24,
    "test_planners_extra.py": 23,
    "test_config_cli.py": 20,
    "test_safety_layer.py": 19,
    "test_operators_cli.py": 19,
    "test_serve_e2e.py": 18,
    "test_records_kill.py": 17,
    "test_planner_paper.py": 15,
    "test_link_fastdecode.py": 15,
    "test_serve_demo.py": 15,
    "test_emulator_failsafes.py": 14,
}


def pytest_configure(config: pytest.Config) -> None:
    """In the controller only (xdist's workers inherit its cache): the kernels compiled before any test."""
    import subprocess

    if hasattr(config, "workerinput"):
        return
    done = subprocess.run(
        [sys.executable, "-c", WARM_UP], check=False, capture_output=True, text=True, timeout=600
    )
    if done.returncode != 0:  # the tests that reach the kernels will say what is wrong, each in its place
        print(f"compiling the kernels ahead failed:\n{done.stderr[-2000:]}", file=sys.stderr)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    problems = []
    for item in items:
        found = sorted({m.name for m in item.iter_markers() if m.name in LAYERS})
        if not found:
            problems.append(
                f"{item.nodeid}: no layer marker (one of {', '.join(LAYERS)};"
                " set pytestmark = pytest.mark.<layer> in the module)"
            )
    if problems:
        raise pytest.UsageError("tests without a layer:\n" + "\n".join(problems))
    items.sort(key=lambda item: -LONGEST_FILES.get(item.path.name, 0))  # stable: a file's own order is kept


@pytest.fixture(autouse=True)
def _browser_present(request: pytest.FixtureRequest) -> None:
    """A browser test fails at once, saying what is missing, when no Chromium is installed (never skipped)."""
    if request.node.get_closest_marker("browser") is None:
        return
    from cdp import MISSING_BROWSER, chromium_path

    if chromium_path() is None:
        pytest.fail(MISSING_BROWSER, pytrace=False)
