"""A real MQTT broker for tests, on a free loopback port: Mosquitto if installed, else amqtt."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from procs import free_port, stop_process, wait_for_port

__all__ = ["Broker", "free_port", "mosquitto_path"]


def mosquitto_path() -> str | None:
    return shutil.which("mosquitto") or (
        "/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None
    )


class Broker:
    """Start/stop a broker process; ``restart()`` keeps the port (the bridge must reconnect)."""

    def __init__(self, port: int | None = None, kind: str | None = None) -> None:
        self.port = port or free_port()
        self.kind = (
            kind or os.environ.get("GCS_TEST_BROKER") or ("mosquitto" if mosquitto_path() else "amqtt")
        )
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
        wait_for_port(self.port, f"the {self.kind} broker")
        return self

    def stop(self) -> None:
        stop_process(self.proc)
        self.proc = None

    def restart(self) -> None:
        self.stop()
        self.start()
