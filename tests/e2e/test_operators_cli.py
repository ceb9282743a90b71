"""``gcs serve``'s bridge options: bad values refused before anything runs; a missing broker changes nothing."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest
from mqtt_broker import free_port

from vehicles.core.config import CONFIG_DIR

pytestmark = pytest.mark.e2e

DEMO = CONFIG_DIR / "demo.toml"


def _serve(*args: str, config=DEMO, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "serve",
            "--status",
            "off",
            "--udp",
            "127.0.0.1:0",
            "--config",
            str(config),
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def _refused(out: subprocess.CompletedProcess, *needles: str) -> None:
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
    for n in needles:
        assert n in out.stderr, out.stderr


def test_bad_bridge_options_name_the_flag_and_the_reason(tmp_path):
    log = ("--log-dir", str(tmp_path))
    _refused(_serve("--mqtt", "http://127.0.0.1:1883", *log), "--mqtt", "mqtt://HOST[:PORT]")
    _refused(_serve("--mqtt", "mqtt://127.0.0.1:99999", *log), "--mqtt", "1..65535")
    _refused(
        _serve("--mqtt", "mqtt://127.0.0.1:1883", "--mqtt-prefix", "fleet/#", *log), "--mqtt-prefix", "'#'"
    )
    _refused(_serve("--http", "localhost:http", *log), "--http", "[HOST:]PORT")
    bad = tmp_path / "bad.toml"
    bad.write_text(DEMO.read_text() + '\n[gcs.bridges]\nmqtt = "mqtt://127.0.0.1"\ncolour = "red"\n')
    _refused(_serve(*log, config=bad), "gcs.bridges.colour", "unknown key")


def test_live_map_port_in_use_is_refused(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        _refused(_serve("--http", str(port), "--log-dir", str(tmp_path)), "--http", "cannot listen")


def test_a_broker_that_is_not_there_does_not_hold_up_the_mission(tmp_path):
    cfg = tmp_path / "short.toml"  # no vehicles will come: the mission ends after its 2 s wait, broker or not
    cfg.write_text(DEMO.read_text().replace("[gcs]\n", "[gcs]\nwait_timeout_s = 2.0\n"))
    out = _serve("--mqtt", f"mqtt://127.0.0.1:{free_port()}", "--log-dir", str(tmp_path), config=cfg)
    assert out.returncode == 4, out.stdout + out.stderr  # "no vehicles", as without a bridge
    assert "Traceback" not in out.stderr
    # from the mission's first record to the summary written at the very end (the process's start-up,
    # seconds of imports on a loaded machine, does not count): the 2 s wait + at most the 2 s final flush
    first = json.loads((tmp_path / "mission.jsonl").read_text().splitlines()[0])["wall"]
    elapsed = (tmp_path / "summary.json").stat().st_mtime - first
    assert elapsed < 2.0 + 2.0 + 6.0, elapsed
    mqtt = json.loads((tmp_path / "summary.json").read_text())["bridges"]["mqtt"]
    assert mqtt["connects"] == 0 and not mqtt["connected"] and mqtt["last_error"]
