"""Where the bridges listen or connect, parsed without importing them (the config validates with these).

``mqtt://HOST[:PORT]`` for the broker, ``[HOST:]PORT`` for the live map's HTTP server (HOST
defaults to loopback: a map of a flying fleet is not for every network the GCS happens to be on).
Both raise ``ValueError`` with the value and the reason.
"""

from __future__ import annotations

import re
from urllib.parse import urlsplit

LOOPBACK = "127.0.0.1"


def parse_mqtt_url(url: str) -> tuple[str, int]:
    """``mqtt://HOST[:PORT]`` -> (host, port); the port defaults to 1883."""
    parts = urlsplit(url)
    if parts.scheme != "mqtt" or not parts.hostname:
        raise ValueError(f"{url!r}: expected mqtt://HOST[:PORT]")
    try:
        port = parts.port or 1883
    except ValueError:
        raise ValueError(f"{url!r}: port must be a number in 1..65535") from None
    if parts.path not in ("", "/") or parts.query or parts.username:
        raise ValueError(f"{url!r}: expected mqtt://HOST[:PORT] (no path, query or credentials)")
    return parts.hostname, port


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
        raise ValueError(f"{prefix!r}: a topic prefix is levels separated by '/', none empty, "
                         "no '+' or '#', not starting with '$'")
    return prefix
