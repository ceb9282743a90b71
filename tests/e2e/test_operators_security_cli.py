"""``gcs serve`` with authenticated operators, as a real process.

Refused before anything runs (exit 2, one line naming the key and the reason): a password in the
URL, a secret file that others may read or that is missing or empty, TLS options on plain
``mqtt://``, a password in clear to another machine, a live map on a non-loopback address without a
token or (on every interface) without host names, a short token.  And one real run against the
TLS + password Mosquitto with a tokened live map: the bridge connects as ``gcs``, the final status
reaches a viewer, the map refuses a command without the token and takes one with it, Chromium
shows the map of the running GCS when opened with the token, and neither the password nor the
token appears in anything the GCS wrote or printed.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from cdp import Browser
from secure_broker import USERS, SecureBroker, viewer_statuses

from vehicles.core.config import CONFIG_DIR

pytestmark = pytest.mark.e2e

DEMO = CONFIG_DIR / "demo.toml"
TOKEN = "f00dfeed" * 5


def serve(
    *args: str, config: Path = DEMO, env: dict[str, str] | None = None, timeout: float = 90
) -> subprocess.CompletedProcess:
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
        env={**os.environ, **(env or {})},
    )


def refused(out: subprocess.CompletedProcess, *needles: str) -> None:
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
    for n in needles:
        assert n in out.stderr, out.stderr


def secret(path: Path, text: str, mode: int = 0o600) -> str:
    path.write_text(text + "\n")
    path.chmod(mode)
    return str(path)


def test_bad_operator_security_options_are_refused_before_anything_runs(tmp_path, capsys, monkeypatch):
    """Two as real processes (exit status, stderr); the rest through the same CLI entry point in-process."""
    from gcs.cli import main

    log = ("--log-dir", str(tmp_path / "logs"))
    out = serve("--mqtt", "mqtts://gcs:hunter2@broker.example", *log)
    refused(out, "mqtt = mqtts://...@broker.example", "no credentials in the URL")
    assert "hunter2" not in out.stderr + out.stdout  # not even in the refusal
    open_pw = secret(tmp_path / "open-pw", "hunter2-hunter2", 0o644)
    refused(
        serve("--mqtt", "mqtts://127.0.0.1", "--mqtt-username", "gcs", "--mqtt-password-file", open_pw, *log),
        "mqtt_password_file",
        "readable by group or others",
        "chmod 600",
    )

    def refused_here(*args: str, needles: tuple[str, ...], env: dict[str, str] | None = None) -> None:
        monkeypatch.delenv("GCS_MQTT_PASSWORD", raising=False)
        for k, v in (env or {}).items():
            monkeypatch.setenv(k, v)
        capsys.readouterr()
        code = main(["serve", "--status", "off", "--udp", "127.0.0.1:0", "--config", str(DEMO), *args, *log])
        err = capsys.readouterr().err
        refused(subprocess.CompletedProcess(args, code, "", err), *needles)

    pw = secret(tmp_path / "pw", "hunter2-hunter2")
    token = secret(tmp_path / "token", TOKEN)
    user = ("--mqtt", "mqtts://127.0.0.1", "--mqtt-username", "gcs")
    refused_here(
        *user, "--mqtt-password-file", str(tmp_path / "nope"), needles=("mqtt_password_file", "cannot read")
    )
    refused_here(
        *user, "--mqtt-password-file", secret(tmp_path / "empty", ""), needles=("mqtt_password_file", "empty")
    )
    refused_here(*user, "--mqtt-password-file", pw, env={"GCS_MQTT_PASSWORD": "x"}, needles=("both set",))
    refused_here(*user, needles=("without a password",))
    refused_here(
        "--mqtt", "mqtt://127.0.0.1", "--mqtt-ca-file", pw, needles=("mqtt_ca_file needs an mqtts://",)
    )
    refused_here(
        "--mqtt", "mqtts://127.0.0.1", "--mqtt-ca-file", pw, needles=("mqtt_ca_file", "not a readable PEM")
    )
    refused_here(
        "--mqtt",
        "mqtt://broker.example",
        "--mqtt-username",
        "gcs",
        env={"GCS_MQTT_PASSWORD": "hunter2"},
        needles=("travels in clear",),
    )
    refused_here("--http", "0.0.0.0:0", needles=("http_token_file",))
    refused_here("--http", "0.0.0.0:0", "--http-token-file", token, needles=("http_hosts", "DNS rebinding"))
    refused_here(
        "--http",
        "127.0.0.1:0",
        "--http-token-file",
        secret(tmp_path / "short", "abc"),
        needles=("at least 16",),
    )
    refused_here("--http", "127.0.0.1:0", "--http-host", "http://gcs.lan/", needles=("http_hosts",))
    assert not (tmp_path / "logs").exists()  # refused before even the log directory


def wait_line(proc: subprocess.Popen, pattern: str, timeout: float = 60.0) -> re.Match:
    """The first stdout line of ``proc`` matching ``pattern`` (blocking reads; the process prints promptly)."""
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        if m := re.search(pattern, line):
            return m
    raise AssertionError(f"gcs serve never printed {pattern!r}: {seen}")


def post(url: str, headers: dict[str, str]) -> int:
    req = urllib.request.Request(
        url, data=b'{"alpha": 0.7}', headers={"Content-Type": "application/json", **headers}
    )
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


@pytest.mark.browser
def test_serve_with_tls_broker_password_and_token_leaks_no_secret(tmp_path):
    cfg = (
        tmp_path / "short.toml"
    )  # no vehicles come: the mission waits 15 s then ends (exit 4), broker or not
    cfg.write_text(DEMO.read_text().replace("[gcs]\n", "[gcs]\nwait_timeout_s = 15.0\n"))
    token = secret(tmp_path / "token", TOKEN)
    logs = tmp_path / "logs"
    browser = Browser()
    browser.wait_ready()  # Chromium's start-up is the expensive part: before the GCS's clock runs

    async def page(port: int) -> str:
        async with browser:
            await browser.goto(f"http://127.0.0.1:{port}/#token={TOKEN}")
            return await browser.wait_for(
                "(t => t.includes('alpha 0.7') && t)(document.getElementById('summary').textContent)",
                timeout=30,
            )

    with SecureBroker() as broker:
        proc = subprocess.Popen(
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
                str(cfg),
                "--log-dir",
                str(logs),
                "--mqtt",
                f"mqtts://127.0.0.1:{broker.port}",
                "--mqtt-username",
                "gcs",
                "--mqtt-ca-file",
                broker.pki.ca_pem,
                "--http",
                "127.0.0.1:0",
                "--http-token-file",
                token,
                "--http-token-view",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "GCS_MQTT_PASSWORD": USERS["gcs"]},
        )
        try:
            port = int(wait_line(proc, r"live map on http://127\.0\.0\.1:(\d+)/").group(1))
            url = f"http://127.0.0.1:{port}/api/cmd/set_alpha"
            codes = [
                post(url, {}),
                post(url, {"Authorization": "Bearer nope"}),
                post(url, {"Authorization": f"Bearer {TOKEN}", "Host": f"evil.example:{port}"}),
                post(url, {"Authorization": f"Bearer {TOKEN}"}),
            ]
            shown = asyncio.run(page(port))  # the map of the running GCS, opened with the token
            states = viewer_statuses(
                broker, "gcs/status", lambda s: s and s[-1]["state"] in ("done", "failed"), timeout=90
            )
            stdout, stderr = proc.communicate(timeout=60)
        finally:
            browser.stop()
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    assert "waiting" in shown, shown  # the phase, and the operator's alpha, on the page
    assert proc.returncode == 4, stdout + stderr  # no vehicles: as without the bridges
    assert codes == [401, 401, 403, 200], codes
    assert states[-1]["message"].startswith("exit 4"), states[-1]
    summary = json.loads((logs / "summary.json").read_text())
    assert summary["bridges"]["mqtt"]["connects"] >= 1 and summary["bridges"]["mqtt"]["last_error"] == ""
    assert summary["bridges"]["http"]["unauthorized"] == 2 and summary["bridges"]["http"]["forbidden"] == 1
    written = stdout + stderr + "".join(p.read_text(errors="replace") for p in logs.iterdir() if p.is_file())
    assert "Bearer" in written or "401" in written or "refused" in written  # the refusals were logged ...
    for leaked in (USERS["gcs"], TOKEN):
        assert leaked not in written, f"a secret appears in the GCS's output or logs: {leaked[:4]}..."
        assert leaked.encode() not in (logs / "mission.tlog").read_bytes()
