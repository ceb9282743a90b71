"""A Mosquitto that requires TLS and a password, with a test CA made on the spot (openssl CLI).

``make_pki(dir)`` writes a throw-away CA, a broker certificate for 127.0.0.1/localhost and a
client certificate, all signed by that CA, plus a second CA that signed nothing of ours (a client
trusting only it must refuse the broker).  :class:`SecureBroker` runs the example configuration of
``config/mosquitto/`` -- the very files an operator installs, with the paths and the port
rewritten -- plus a second TLS listener that also requires a client certificate.
"""

from __future__ import annotations

import os
import shutil
import ssl
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Self

from mqtt_broker import mosquitto_path
from procs import free_port, stop_process, wait_for_port

from vehicles.core.config import CONFIG_DIR

EXAMPLE = CONFIG_DIR / "mosquitto"
USERS = {"gcs": "gcs-secret-5a1f", "operator": "op-secret-77c2", "viewer": "view-secret-0b9e"}


def _openssl(*args: str, cwd: Path) -> None:
    out = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args)}: {out.stderr.strip()}")


def _key(name: str, cwd: Path) -> None:
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", name, cwd=cwd)
    os.chmod(cwd / name, 0o600)


def _ca(name: str, cwd: Path) -> None:
    _key(f"{name}.key", cwd)
    _openssl(
        "req",
        "-x509",
        "-new",
        "-key",
        f"{name}.key",
        "-out",
        f"{name}.pem",
        "-days",
        "2",
        "-subj",
        f"/CN=gcs test {name}",
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign",
        cwd=cwd,
    )


def _signed(name: str, cn: str, ext: str, cwd: Path) -> None:
    _key(f"{name}.key", cwd)
    _openssl("req", "-new", "-key", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={cn}", cwd=cwd)
    (cwd / f"{name}.ext").write_text(ext)
    _openssl(
        "x509",
        "-req",
        "-in",
        f"{name}.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        f"{name}.pem",
        "-days",
        "2",
        "-extfile",
        f"{name}.ext",
        cwd=cwd,
    )


@dataclass(frozen=True)
class Pki:
    dir: Path

    def __getattr__(self, name: str) -> str:  # pki.ca_pem -> "<dir>/ca.pem"
        stem, _, ext = name.rpartition("_")
        return str(self.dir / f"{stem}.{ext}")


def make_pki(where: Path) -> Pki:
    where.mkdir(parents=True, exist_ok=True)
    _ca("ca", where)
    _ca("other_ca", where)
    _signed(
        "broker",
        "localhost",
        "subjectAltName=IP:127.0.0.1,DNS:localhost\nextendedKeyUsage=serverAuth\n",
        where,
    )
    _signed("client", "gcs", "extendedKeyUsage=clientAuth\n", where)
    return Pki(where)


def wait_for_tls(port: int, ca: str, timeout: float = 30.0) -> None:
    """Until a TLS handshake with the broker succeeds (it listens and its certificate is ours)."""
    wait_for_port(
        port,
        "mosquitto's TLS listener (a handshake with the test CA)",
        timeout,
        tls=ssl.create_default_context(cafile=ca),
    )


class SecureBroker:
    """Mosquitto on two TLS listeners: ``port`` (password) and ``cert_port`` (password + client cert)."""

    def __init__(self) -> None:
        if mosquitto_path() is None:
            raise RuntimeError("mosquitto is not installed (Debian package 'mosquitto'; make system-deps)")
        self.dir = Path(tempfile.mkdtemp(prefix="mqtts-"))
        self.pki = make_pki(self.dir)
        self.port, self.cert_port = free_port(), free_port()
        self.proc: subprocess.Popen | None = None
        self.log = self.dir / "mosquitto.log"
        passwd = self.dir / "passwd"
        passwd.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
        subprocess.run(["mosquitto_passwd", "-U", str(passwd)], check=True, capture_output=True)
        shutil.copy(EXAMPLE / "acl", self.dir / "acl")
        conf = (EXAMPLE / "gcs.conf").read_text().replace("/etc/mosquitto/gcs/", f"{self.dir}/")
        assert "listener 8883\n" in conf
        conf = conf.replace("listener 8883\n", f"listener {self.port} 127.0.0.1\n")
        conf += (
            f"\nlistener {self.cert_port} 127.0.0.1\ncafile {self.dir}/ca.pem\ncertfile {self.dir}/broker.pem\n"
            f"keyfile {self.dir}/broker.key\nrequire_certificate true\n"
            f"log_dest file {self.log}\nlog_type all\nuser {_user()}\n"
        )
        (self.dir / "mosquitto.conf").write_text(conf)  # "user": as root, mosquitto would drop to "mosquitto"

    def start(self) -> SecureBroker:
        self.proc = subprocess.Popen(
            [mosquitto_path(), "-c", str(self.dir / "mosquitto.conf")],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            wait_for_tls(self.port, self.pki.ca_pem)
        except AssertionError:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        stop_process(self.proc)
        self.proc = None

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _user() -> str:
    import pwd

    return pwd.getpwuid(os.getuid()).pw_name


def viewer_statuses(broker: SecureBroker, topic: str, until, timeout: float = 60.0) -> list[dict]:
    """JSON payloads on ``topic`` seen by the read-only ``viewer`` until ``until(payloads)`` holds (blocking)."""
    import asyncio
    import json
    import uuid

    import aiomqtt

    async def run() -> list[dict]:
        got: list[dict] = []
        ctx = ssl.create_default_context(cafile=broker.pki.ca_pem)
        try:
            async with asyncio.timeout(timeout):
                async with aiomqtt.Client(
                    "127.0.0.1",
                    broker.port,
                    identifier=f"viewer-{uuid.uuid4().hex[:8]}",
                    username="viewer",
                    password=USERS["viewer"],
                    tls_context=ctx,
                ) as c:
                    await c.subscribe(topic, qos=1)
                    async for m in c.messages:
                        got.append(json.loads(m.payload))
                        if until(got):
                            return got
        except TimeoutError:
            raise AssertionError(
                f"viewer never saw what was awaited on {topic} in {timeout} s: {got}"
            ) from None
        return got

    return asyncio.run(run())
