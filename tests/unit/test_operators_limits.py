"""Pure pieces of the operators' security: the log rate limit, secret files, URL and config checks."""

from __future__ import annotations

import logging

import pytest
from pydantic import ValidationError

from gcs.bridges.access import AccessPolicy
from gcs.bridges.addresses import is_loopback, parse_mqtt_url
from gcs.bridges.credentials import CredentialError, Credentials, load_credentials, read_secret
from gcs.bridges.loglimit import RateLimit
from gcs.config_gcs import BridgesConfig

pytestmark = pytest.mark.unit


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_log_lines_are_limited_per_second_and_the_rest_counted():
    clock = Clock()
    limit = RateLimit(per_second=10, burst=20, clock=clock)
    logger = logging.getLogger("test.loglimit")
    logger.propagate = False
    lines: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            lines.append(record.getMessage())

    logger.addHandler(Keep())
    logger.addFilter(limit)
    for i in range(10_000):  # a flood within one instant: the burst passes, the rest is counted
        logger.warning("refused %d", i)
    assert len(lines) == 20 and limit.suppressed == 9_980
    clock.t += 1.0  # one second later: ten more, the first saying how many were held back
    for i in range(100):
        logger.warning("later %d", i)
    assert len(lines) == 30 and limit.suppressed == 9_980 + 90
    assert lines[20] == "later 0 (9980 earlier lines suppressed by the log rate limit)"
    assert lines[21] == "later 1"
    clock.t += 3600.0  # an hour of quiet refills the bucket only up to the burst
    for i in range(100):
        logger.warning("again %d", i)
    assert len(lines) == 50


def test_secret_files_must_be_private_non_empty_and_are_never_shown(tmp_path):
    p = tmp_path / "s"
    p.write_text("  s3cret-s3cret-s3cret \nsecond line ignored\n")
    p.chmod(0o600)
    assert read_secret(str(p), "k") == "s3cret-s3cret-s3cret"
    p.chmod(0o640)
    with pytest.raises(CredentialError, match=r"k = .*readable by group or others \(mode 640\); chmod 600"):
        read_secret(str(p), "k")
    (tmp_path / "e").write_text("\n \n")
    (tmp_path / "e").chmod(0o600)
    with pytest.raises(CredentialError, match="empty"):
        read_secret(str(tmp_path / "e"), "k")
    with pytest.raises(CredentialError, match="cannot read"):
        read_secret(str(tmp_path / "missing"), "k")
    assert "hidden" not in repr(Credentials("u", "hidden", None, "hidden"))


def test_credentials_come_from_a_file_or_the_environment_never_both(tmp_path):
    pw = tmp_path / "pw"
    pw.write_text("from-the-file\n")
    pw.chmod(0o600)
    url = "mqtts://127.0.0.1:8883"
    assert (
        load_credentials(
            BridgesConfig(mqtt=url, mqtt_username="gcs", mqtt_password_file=str(pw)), environ={}
        ).mqtt_password
        == "from-the-file"
    )
    assert (
        load_credentials(
            BridgesConfig(mqtt=url, mqtt_username="gcs"), environ={"GCS_MQTT_PASSWORD": "from-env"}
        ).mqtt_password
        == "from-env"
    )
    with pytest.raises(CredentialError, match="both set"):
        load_credentials(
            BridgesConfig(mqtt=url, mqtt_username="gcs", mqtt_password_file=str(pw)),
            environ={"GCS_MQTT_PASSWORD": "x"},
        )
    with pytest.raises(CredentialError, match="without mqtt_username"):
        load_credentials(BridgesConfig(mqtt=url, mqtt_password_file=str(pw)), environ={})
    # plain mqtt:// with a password: only to this machine
    assert (
        load_credentials(
            BridgesConfig(mqtt="mqtt://127.0.0.1", mqtt_username="gcs"), environ={"GCS_MQTT_PASSWORD": "p"}
        ).mqtt_tls
        is None
    )
    with pytest.raises(CredentialError, match="travels in clear"):
        load_credentials(
            BridgesConfig(mqtt="mqtt://10.0.0.2", mqtt_username="gcs"), environ={"GCS_MQTT_PASSWORD": "p"}
        )


def test_broker_urls_and_address_kinds():
    assert parse_mqtt_url("mqtts://broker.lan") == ("broker.lan", 8883, True)
    assert parse_mqtt_url("mqtts://broker.lan:9883").port == 9883
    assert parse_mqtt_url("mqtt://broker.lan").tls is False
    for bad, why in [
        ("mqtts://u:p@h", "no credentials"),
        ("mqtts://u@h", "no credentials"),
        ("ws://h", "mqtts://HOST"),
        ("mqtts://h/x", "no path"),
        ("mqtts://h:0x1", "1..65535"),
    ]:
        with pytest.raises(ValueError, match=why):
            parse_mqtt_url(bad)
    assert (
        is_loopback("127.0.0.1")
        and is_loopback("127.3.2.1")
        and is_loopback("::1")
        and is_loopback("localhost")
    )
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2") and not is_loopback("gcs.lan")


def test_config_refuses_setups_that_would_authenticate_nobody():
    def problems(**kw) -> str:
        with pytest.raises(ValidationError) as e:
            BridgesConfig(**kw)
        return str(e.value)

    assert "needs an mqtts://" in problems(mqtt="mqtt://h", mqtt_ca_file="ca.pem")
    assert "without mqtt_cert_file" in problems(mqtt="mqtts://h", mqtt_key_file="k.pem")
    assert "http_token_file" in problems(http="192.168.1.2:8080")
    assert "http_hosts" in problems(http="0.0.0.0:8080", http_token_file="t")
    assert "http_token_view needs" in problems(http="8080", http_token_view=True)
    assert "a host name or IP address" in problems(http="8080", http_hosts=["gcs.lan:8080"])
    ok = BridgesConfig(
        http="0.0.0.0:8080", http_token_file="t", http_hosts=["gcs.lan", "192.168.1.2", "[fd00::1]"]
    )
    policy = AccessPolicy.for_server("0.0.0.0", 8080, ok.http_hosts, token="t" * 16)
    assert policy.check("GET", "/", {"Host": "GCS.lan:8080"}) is None
    assert policy.check("GET", "/", {"Host": "[fd00::1]:8080"}) is None
    assert policy.check("GET", "/", {"Host": "gcs.lan.evil.example:8080"}).status == 403
    assert policy.check("GET", "/", {}).status == 403  # HTTP/1.0 without Host: not one of our names


def test_oversized_commands_are_refused_and_not_echoed():
    import asyncio
    import json as json_

    from gcs.bridges.operator_commands import execute

    calls: list[str] = []

    async def handler(verb, req) -> None:
        calls.append(verb)

    big = json_.dumps({"request_id": "r", "pad": "x" * 5000}).encode()
    long_id = json_.dumps({"request_id": "i" * 200}).encode()
    r1 = asyncio.run(execute("pause", big, handler))
    r2 = asyncio.run(execute("pause", long_id, handler))
    r3 = asyncio.run(execute("v" * 10_000, b"{}", handler))
    assert not r1.ok and "at most 4096" in r1.error and r1.request_id is None
    assert not r2.ok and r2.request_id is None and "at most 128 characters" in r2.error
    assert not r3.ok and len(r3.verb) <= 67 and len(r3.error) < 200
    assert calls == []
