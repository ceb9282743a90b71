"""Operator commands, whichever way they arrive (MQTT ``P/cmd/<verb>``, the live map's POST).

One function, :func:`execute`, parses and validates the payload (a JSON object, possibly empty,
see :class:`~gcs.bridges.messages.CommandRequest`), runs the handler, and turns every outcome into
a :class:`~gcs.bridges.messages.CommandResult`: ok, malformed (which field, why), refused (the
handler's reason, :class:`CommandRefused`) or failed.  It never raises, so no bad command can take
a bridge -- or the mission behind it -- down; a malformed one never reaches the handler.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Awaitable, Callable

from pydantic import ValidationError

from gcs.bridges.messages import VERBS, CommandRequest, CommandResult

log = logging.getLogger("gcs.commands")

MAX_PAYLOAD = 4096  # a command is a few dozen bytes; more is refused before parsing
MAX_REQUEST_ID = 128


class CommandRefused(Exception):
    """Raised by a command handler to refuse a valid command (the reason goes to the operator)."""


CommandHandler = Callable[[str, CommandRequest], Awaitable[None]]


async def execute(
    verb: str, payload: object, handler: CommandHandler | None, source: str = ""
) -> CommandResult:
    """Validate ``payload`` for ``verb``, run ``handler``; the answer for the operator, never an exception."""
    request_id = None
    verb = verb if len(verb) <= 64 else verb[:64] + "..."  # it is echoed in the log and the answer

    def error(reason: str) -> CommandResult:
        log.warning("%scommand %s rejected: %s", f"{source} " if source else "", verb, reason)
        return CommandResult(time=time.time(), verb=verb, request_id=request_id, ok=False, error=reason)

    try:
        raw = payload if isinstance(payload, (bytes, bytearray)) else str(payload or "").encode()
        if len(raw) > MAX_PAYLOAD:
            raise ValueError(f"payload of {len(raw)} bytes (at most {MAX_PAYLOAD})")
        data = json.loads(raw) if raw.strip() else {}
        if not isinstance(data, dict):
            raise ValueError("payload must be a JSON object")  # noqa: TRY004 - reported as malformed
        rid = data.get("request_id")
        request_id = (
            rid if isinstance(rid, str) and len(rid) <= MAX_REQUEST_ID else None
        )  # echoed: keep it small
        if verb not in VERBS:
            raise ValueError(f"unknown command {verb!r} (known: {', '.join(VERBS)})")
        request = CommandRequest.model_validate(data)
        if verb == "set_alpha" and request.alpha is None:
            raise ValueError("set_alpha needs a field 'alpha' in [0, 1]")
        if verb == "unblock" and request.sysid is None:
            raise ValueError("unblock needs a field 'sysid' in 1..255")
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"]) or "payload"
        return error(f"{where}: {err['msg']}")
    except (ValueError, UnicodeDecodeError) as exc:
        return error(f"malformed command: {exc}")
    try:
        if handler is None:
            raise CommandRefused("this ground station takes no commands")
        await handler(verb, request)
    except CommandRefused as exc:
        return error(f"refused: {exc}")
    except Exception as exc:  # a failing handler must not take the bridge (or the mission) down
        log.exception("command %s failed", verb)
        return error(f"failed: {type(exc).__name__}: {exc}")
    log.info("%scommand %s done", f"{source} " if source else "", verb)
    return CommandResult(time=time.time(), verb=verb, request_id=request_id, ok=True)
