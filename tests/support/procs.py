"""Starting and stopping the helper processes of tests (brokers, browsers): one way, so every one is cleaned up.

Why one module: each helper process is started, awaited until it *answers* (a condition, never a
sleep) and ended with SIGTERM then SIGKILL; written once, a fix (e.g. a longer grace) reaches all.
"""

from __future__ import annotations

import re
import signal
import socket
import ssl
import subprocess

from waiting import Deadline, wait_until


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def accepts(port: int, tls: ssl.SSLContext | None = None) -> bool:
    """Whether 127.0.0.1:``port`` accepts a connection (and, with ``tls``, completes a handshake with our CA)."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1) as raw:
            if tls is not None:
                tls.wrap_socket(raw, server_hostname="127.0.0.1").close()
            return True
    except (OSError, ssl.SSLError):
        return False


def wait_for_port(port: int, what: str, timeout: float = 30.0, tls: ssl.SSLContext | None = None) -> None:
    """Block until :func:`accepts` holds; AssertionError naming ``what`` (e.g. "the broker") otherwise."""
    wait_until(
        lambda: accepts(port, tls), f"{what} to accept connections on 127.0.0.1:{port}", timeout, poll=0.05
    )


def read_until(
    proc: subprocess.Popen, pattern: str | re.Pattern, what: str, lines: list[str], timeout: float = 120.0
) -> re.Match:
    """Read ``proc``'s stdout lines into ``lines`` until one matches ``pattern`` (e.g. its "ready:" line).

    AssertionError naming ``what`` if the process closes its output first or the deadline passes
    (checked between lines: a process that prints nothing at all is caught by its own exit).
    """
    deadline = Deadline(timeout, what)
    while line := proc.stdout.readline():
        lines.append(line)
        if m := re.search(pattern, line):
            return m
        deadline.check("".join(lines)[-2000:])
    raise AssertionError(f"{what}: the process ended its output first: {''.join(lines)[-2000:]}")


def stop_process(proc: subprocess.Popen | None, grace: float = 5.0, sig: int = signal.SIGTERM) -> None:
    """End ``proc``: ``sig`` (SIGINT for one that shuts down cleanly), then SIGKILL after ``grace`` s.

    Idempotent: None or a process that already exited is a no-op.
    """
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(sig)
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(grace)
