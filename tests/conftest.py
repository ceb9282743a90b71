"""Every test belongs to a layer (unit, integration, e2e, browser): checked at collection.

Why: `make test-fast` selects the unit layer with ``-m unit``, and the README says what each layer
proves; a module without its ``pytestmark`` would silently fall out of that picture, so collection
refuses it with the test's name.  (A test may add ``browser`` to its module's layer when it also
drives Chromium.)
"""

from __future__ import annotations

import pytest

LAYERS = ("unit", "integration", "e2e", "browser")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    problems = []
    for item in items:
        found = sorted({m.name for m in item.iter_markers() if m.name in LAYERS})
        if not found:
            problems.append(f"{item.nodeid}: no layer marker (one of {', '.join(LAYERS)};"
                            " set pytestmark = pytest.mark.<layer> in the module)")
    if problems:
        raise pytest.UsageError("tests without a layer:\n" + "\n".join(problems))


@pytest.fixture(autouse=True)
def _browser_present(request: pytest.FixtureRequest) -> None:
    """A browser test fails at once, saying what is missing, when no Chromium is installed (never skipped)."""
    if request.node.get_closest_marker("browser") is None:
        return
    from cdp import MISSING_BROWSER, chromium_path

    if chromium_path() is None:
        pytest.fail(MISSING_BROWSER, pytrace=False)
