"""How every command line (``gcs``, ``sim_vehicles``) reports what stops it: one line on stderr, an exit status.

A refused configuration is exit status 2, before any work starts; so is a command that needs an
optional extra which is not installed (the line says which to install); an operating-system error
(a port in use, a file that cannot be written) is exit status 1; Ctrl-C is 130.  None of them prints
a traceback: those are for the errors nobody expected.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
import threading
from collections.abc import Callable

from vehicles.core.config import ConfigError
from vehicles.extras import missing_extra

EXIT_CONFIG = 2
EXIT_MISSING_EXTRA = 2  # like a config error: the one line says what to install
EXIT_OS_ERROR = 1
EXIT_INTERRUPTED = 130


def run_command(prog: str, call: Callable[[], int]) -> int:
    """Run ``call`` (a parsed command's handler) and turn the expected failures into ``prog: reason``."""
    try:
        return call()
    except ConfigError as exc:
        print(f"{prog}: config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except ModuleNotFoundError as exc:
        reason = missing_extra(exc)
        if reason is None:
            raise
        print(f"{prog}: {reason}", file=sys.stderr)
        return EXIT_MISSING_EXTRA
    except OSError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return EXIT_OS_ERROR
    except KeyboardInterrupt:  # before a command's own signal handlers are installed
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def ignore_further_stops(loop: asyncio.AbstractEventLoop | None = None) -> None:
    """The process is stopping for good: from now on SIGINT and SIGTERM are ignored, not a KeyboardInterrupt.

    Why: when a command drops its loop's signal handlers (or its loop closes), Python's default SIGINT
    handler comes back.  A second Ctrl-C, or a supervisor's SIGTERM right after our SIGINT, in the last
    moments of a clean exit then raised KeyboardInterrupt in the middle of closing the logs and sockets,
    or turned exit 0 into death by SIGINT (-2; seen under load as a test sending SIGTERM then SIGINT).
    The work these signals ask to stop is already stopping; only what remains is closing down.
    """
    if threading.current_thread() is not threading.main_thread():
        return  # only the main thread may set handlers; a loop in another thread never had them
    for sig in (signal.SIGINT, signal.SIGTERM):
        if loop is not None:
            with contextlib.suppress(Exception):
                loop.remove_signal_handler(sig)
        signal.signal(sig, signal.SIG_IGN)
