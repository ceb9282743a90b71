"""Starting and stopping the helper processes of tests (brokers, browsers): one way, so every one is cleaned up.

Why one module: each helper process is started, awaited until it *answers* (a condition, never a
sleep) and ended with SIGTERM then SIGKILL; written once, a fix (e.g. a longer grace) reaches all.
"""

from __future__ import annotations

import socket
import ssl
import subprocess

from waiting import wait_until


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
    wait_until(lambda: accepts(port, tls), f"{what} to accept connections on 127.0.0.1:{port}", timeout, poll=0.05)


def stop_process(proc: subprocess.Popen | None, grace: float = 5.0) -> None:
    """End ``proc``: SIGTERM, then SIGKILL after ``grace`` s (idempotent; None or an exited one is a no-op)."""
    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(grace)
