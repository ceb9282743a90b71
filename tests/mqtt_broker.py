"""A real MQTT broker for tests, on a free loopback port: Mosquitto if installed, else amqtt."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.02)
    raise TimeoutError(f"broker did not open 127.0.0.1:{port} within {timeout:.0f} s")


def mosquitto_path() -> str | None:
    return shutil.which("mosquitto") or ("/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None)


class Broker:
    """Start/stop a broker process; ``restart()`` keeps the port (the bridge must reconnect)."""

    def __init__(self, port: int | None = None, kind: str | None = None) -> None:
        self.port = port or free_port()
        self.kind = kind or os.environ.get("GCS_TEST_BROKER") or ("mosquitto" if mosquitto_path() else "amqtt")
        self.dir = Path(tempfile.mkdtemp(prefix="mqtt-"))
        self.proc: subprocess.Popen | None = None

    def command(self) -> list[str]:
        mosquitto = mosquitto_path()
        if self.kind == "mosquitto" and mosquitto:
            conf = self.dir / "mosquitto.conf"
            conf.write_text(f"listener {self.port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
            return [mosquitto, "-c", str(conf)]
        conf = self.dir / "amqtt.yaml"
        conf.write_text(
            f"listeners:\n  default:\n    type: tcp\n    bind: 127.0.0.1:{self.port}\n"
            "auth:\n  allow-anonymous: true\n"
        )
        return [sys.executable, "-m", "amqtt.scripts.broker_script", "-c", str(conf)]

    def start(self) -> Broker:
        self.proc = subprocess.Popen(self.command(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for_port(self.port)
        return self

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc = None

    def restart(self) -> None:
        self.stop()
        self.start()
