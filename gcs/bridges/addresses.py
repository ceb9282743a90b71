"""Where the bridges listen or connect, parsed without importing them (the config validates with these).

``mqtt[s]://HOST[:PORT]`` for the broker, ``[HOST:]PORT`` for the live map's HTTP server (HOST
defaults to loopback: a map of a flying fleet is not for every network the GCS happens to be on).
Both raise ``ValueError`` with the value and the reason.
"""

from __future__ import annotations

import ipaddress
import re
from typing import NamedTuple
from urllib.parse import urlsplit

LOOPBACK = "127.0.0.1"
WILDCARDS = ("0.0.0.0", "::", "")  # every interface


class BrokerAddress(NamedTuple):
    """Where the broker is and whether the connection is TLS (``mqtts://``)."""

    host: str
    port: int
    tls: bool = False


MQTT_PORTS = {"mqtt": 1883, "mqtts": 8883}


def parse_mqtt_url(url: str) -> BrokerAddress:
    """``mqtt://HOST[:PORT]`` (port 1883) or ``mqtts://HOST[:PORT]`` (TLS, port 8883) -> address.

    Credentials are refused in the URL: a URL travels on command lines, in ``ps`` and in logs, so
    the username is its own key and the password comes from a file or the environment.
    """
    parts = urlsplit(url)
    if parts.scheme not in MQTT_PORTS or not parts.hostname:
        raise ValueError(f"{url!r}: expected mqtt://HOST[:PORT] or mqtts://HOST[:PORT]")
    try:
        port = parts.port or MQTT_PORTS[parts.scheme]
    except ValueError:
        raise ValueError(f"{url!r}: port must be a number in 1..65535") from None
    if parts.username is not None or parts.password is not None:
        raise ValueError(
            f"mqtt = {parts.scheme}://...@{parts.hostname}: no credentials in the URL (they would show in "
            "ps and logs): use mqtt_username and mqtt_password_file or $GCS_MQTT_PASSWORD"
        )
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        raise ValueError(f"{url!r}: expected {parts.scheme}://HOST[:PORT] (no path or query)")
    return BrokerAddress(parts.hostname, port, parts.scheme == "mqtts")


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``: addresses only this machine can reach."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_http_address(value: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); HOST defaults to 127.0.0.1, PORT 0 picks a free one."""
    host, _, port = value.rpartition(":")
    host = host.strip("[]") or LOOPBACK
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{value!r}: expected [HOST:]PORT with PORT in 0..65535")
    return host, int(port)


_LEVEL = re.compile(r"^[^+#/\x00]+$")


def check_prefix(prefix: str) -> str:
    """A topic prefix is one or more non-empty levels without MQTT wildcards (``+``, ``#``) or ``$``."""
    if not prefix or prefix.startswith("$") or not all(_LEVEL.match(level) for level in prefix.split("/")):
        raise ValueError(
            f"{prefix!r}: a topic prefix is levels separated by '/', none empty, "
            "no '+' or '#', not starting with '$'"
        )
    return prefix
