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
