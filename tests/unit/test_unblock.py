"""An operator decides about a blocked sysid: the ``unblock`` command, from its validation to the roster."""

from __future__ import annotations

import asyncio

import pytest

from gcs.bridges.operator_commands import execute
from gcs.config import load_live_config
from gcs.roster import Roster

pytestmark = pytest.mark.unit


def test_unblock_needs_a_sysid_and_hands_it_to_the_mission():
    calls = []

    async def handler(verb, request):
        calls.append((verb, request.sysid))

    missing = asyncio.run(execute("unblock", b"{}", handler))
    bad = asyncio.run(execute("unblock", b'{"sysid": 300}', handler))
    good = asyncio.run(execute("unblock", b'{"sysid": 2, "request_id": "op-7"}', handler))
    assert not missing.ok and "needs a field 'sysid'" in missing.error
    assert not bad.ok and bad.error.startswith("sysid:")
    assert good.ok and good.request_id == "op-7" and calls == [("unblock", 2)]


def test_a_blocked_sysid_is_eligible_again_only_once_an_operator_resolves_it():
    roster = Roster.from_config(load_live_config().gcs)
    roster.block(2, "two addresses speak for it")
    assert 2 in roster.blocked
    assert roster.resolve(2) and 2 not in roster.blocked
    assert not roster.resolve(2)  # a second decision changes nothing
