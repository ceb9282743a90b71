"""Who may see the live map and who may command through it: one pure decision per HTTP request.

The checks, in order (the first that fails answers):

1. **Host** must be one of the map's own names (loopback's, the address it is bound to, and
   ``http_hosts``) with its port, else 403.  This is what defeats DNS rebinding: a hostile page
   whose name the attacker re-points at the GCS still sends *its* name in Host.
2. **Origin**, when a browser sends one, must be ``http[s]://<one of those names>:<port>``, else
   403.  It is compared with the allow-list, not with the Host header: under DNS rebinding Host
   and Origin are both the attacker's and agree with each other.
3. **Token.** With a token configured, a command (``POST /api/cmd/...``) needs
   ``Authorization: Bearer <token>``, and so does viewing (``/events``, ``/api/snapshot``) when
   ``token_view`` is on; else 401.  Without a token (loopback only; the config refuses more), a
   command is taken only from a page of an allowed origin: a POST without Origin -- ``curl``, a
   script -- gets 401, since nothing tells it apart from any other program on the network path.

The page itself (HTML, script, style) is public: it holds no data and asks for the token.
"""

from __future__ import annotations

import hmac
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from urllib.parse import urlsplit

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
VIEW_PATHS = ("/events", "/api/snapshot")
COMMAND_PREFIX = "/api/cmd/"


@dataclass(frozen=True)
class Refusal:
    status: int  # 401 or 403
    reason: str


def split_host(value: str) -> tuple[str, int | None]:
    """``name[:port]`` or ``[v6][:port]`` -> (lower-case name, port or None); a bad port is ``-1``."""
    value = value.strip().lower()
    if value.startswith("["):
        name, _, rest = value.partition("]")
        name += "]"
        port = rest[1:] if rest.startswith(":") else None
    else:
        name, sep, port = value.rpartition(":")
        if not sep:
            name, port = value, None
    if port is None or port == "":
        return name, None
    return name, int(port) if port.isdigit() else -1


@dataclass(frozen=True)
class AccessPolicy:
    names: frozenset[str]
    port: int
    token: str | None = None
    token_view: bool = False
    scheme: str = "http"  # "https" when the map is served over TLS: an http:// origin is then another one

    @classmethod
    def for_server(
        cls,
        bind_host: str,
        port: int,
        hosts: Iterable[str] = (),
        token: str | None = None,
        token_view: bool = False,
        scheme: str = "http",
    ) -> AccessPolicy:
        """The names a server bound to ``bind_host:port`` answers to."""
        names = {*LOOPBACK_NAMES, *(h.lower() for h in hosts)}
        if bind_host not in ("", "0.0.0.0", "::"):
            names.add(
                f"[{bind_host}]" if ":" in bind_host and not bind_host.startswith("[") else bind_host.lower()
            )
        return cls(frozenset(names), port, token, token_view, scheme)

    def _our_host(self, value: str, default_port: int) -> bool:
        name, port = split_host(value)
        return name in self.names and (port if port is not None else default_port) == self.port

    def origin_allowed(self, origin: str) -> bool:
        parts = urlsplit(origin)
        if parts.scheme != self.scheme or not parts.netloc or parts.path not in ("", "/"):
            return False
        return self._our_host(parts.netloc, 80 if parts.scheme == "http" else 443)

    def check(self, method: str, path: str, headers: Mapping[str, str]) -> Refusal | None:
        """None if the request may go on, else why not (status and a reason for the client)."""
        host = headers.get("Host", "")
        if not self._our_host(host, 80):
            return Refusal(403, f"Host {host!r} is not a name of this ground station (http_hosts)")
        origin = headers.get("Origin")
        if origin is not None and not self.origin_allowed(origin):
            return Refusal(403, f"origin {origin} may not use this ground station")
        command = path.startswith(COMMAND_PREFIX)
        if self.token is not None and (command or (self.token_view and path in VIEW_PATHS)):
            if not self._bearer_ok(headers.get("Authorization", "")):
                return Refusal(401, "a bearer token is needed (Authorization: Bearer <token>)")
        elif command and method == "POST" and origin is None:
            return Refusal(
                401,
                "a command without an Origin (not from the map page) needs a bearer token: "
                "start gcs serve with --http-token-file",
            )
        return None

    def _bearer_ok(self, header: str) -> bool:
        scheme, _, credential = header.partition(" ")
        assert self.token is not None
        return scheme.lower() == "bearer" and hmac.compare_digest(
            credential.strip().encode(), self.token.encode()
        )
