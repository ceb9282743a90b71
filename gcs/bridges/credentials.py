"""The bridges' secrets and certificates, read once, checked before anything flies, never shown.

A secret (the MQTT password, the live map's bearer token) comes from a file or, for the MQTT
password, from the environment -- never from the command line, where ``ps`` and shell histories
show it, and never from the config file, which ``gcs serve`` copies into its mission log.  A secret
file must be private to its owner (like ``ssh`` with a private key): one that the group or others
may read is refused, since someone else on the machine may already know it.

:func:`load_credentials` returns the secrets and the TLS context of the MQTT connection, or raises
:class:`CredentialError` with one line per problem (the file, the key behind it, what is wrong).
The secrets' ``repr`` is hidden, so no traceback or debug print writes them into a log.
"""

from __future__ import annotations

import os
import ssl
import stat
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from gcs.bridges.addresses import is_loopback, parse_mqtt_url

if TYPE_CHECKING:
    from gcs.config_gcs import BridgesConfig

PASSWORD_ENV = "GCS_MQTT_PASSWORD"
MIN_TOKEN_CHARS = 16


class CredentialError(ValueError):
    """Raised with one line per problem (file, key, reason)."""


@dataclass(frozen=True)
class Credentials:
    """What the bridges need to authenticate; secrets excluded from ``repr``."""

    mqtt_username: str | None = None
    mqtt_password: str | None = field(default=None, repr=False)
    mqtt_tls: ssl.SSLContext | None = None
    http_token: str | None = field(default=None, repr=False)
    http_tls: ssl.SSLContext | None = None


def read_secret(path: str, key: str) -> str:
    """The first line of ``path``, stripped; refused if missing, empty, or readable by others."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CredentialError(f"{key} = {path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CredentialError(f"{key} = {path}: not UTF-8 text") from None
    if not stat.S_ISREG(mode):
        raise CredentialError(f"{key} = {path}: not a regular file")
    if mode & 0o077:
        raise CredentialError(
            f"{key} = {path}: readable by group or others (mode {stat.S_IMODE(mode):03o}); chmod 600 {path}"
        )
    secret = text.strip().splitlines()[0].strip() if text.strip() else ""
    if not secret:
        raise CredentialError(f"{key} = {path}: empty")
    return secret


def tls_context(ca_file: str | None, cert_file: str | None, key_file: str | None) -> ssl.SSLContext:
    """A client context that verifies the broker (``ca_file``, else the system's CAs) and its name.

    ``cert_file`` (with ``key_file``, unless the key is in the same PEM) is our client certificate,
    for a broker that asks for one (Mosquitto ``require_certificate true``).
    """
    try:
        ctx = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=ca_file)
    except (OSError, ssl.SSLError) as exc:
        raise CredentialError(
            f"mqtt_ca_file = {ca_file}: not a readable PEM CA file ({_reason(exc)})"
        ) from None
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    if cert_file is not None:
        _load_own(ctx, cert_file, key_file, "mqtt", "the client certificate and key")
    return ctx


def server_tls_context(cert_file: str, key_file: str | None) -> ssl.SSLContext:
    """The live map's HTTPS context (TLS 1.2 at least), from our certificate and key."""
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    _load_own(ctx, cert_file, key_file, "http", "the certificate and key")
    return ctx


def _load_own(ctx: ssl.SSLContext, cert_file: str, key_file: str | None, prefix: str, what: str) -> None:
    """Our certificate chain into ``ctx``; the key must be private to us (``<prefix>_key_file``)."""
    if key_file is not None:
        _private(key_file, f"{prefix}_key_file")
    try:
        ctx.load_cert_chain(cert_file, key_file)
    except (OSError, ssl.SSLError) as exc:
        raise CredentialError(
            f"{prefix}_cert_file = {cert_file}: cannot load {what} ({_reason(exc)})"
        ) from None


def _private(path: str, key: str) -> None:
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise CredentialError(f"{key} = {path}: cannot read: {exc.strerror or exc}") from None
    if mode & 0o077:
        raise CredentialError(
            f"{key} = {path}: readable by group or others (mode {stat.S_IMODE(mode):03o}); chmod 600 {path}"
        )


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or getattr(exc, "reason", None) or str(exc) or type(exc).__name__


def load_credentials(b: BridgesConfig, environ: Mapping[str, str] | None = None) -> Credentials:
    """Read every secret and certificate ``[gcs.bridges]`` names; all problems at once."""
    env = os.environ if environ is None else environ
    problems: list[str] = []
    password = token = None
    tls = http_tls = None

    def attempt(fn, *args):
        try:
            return fn(*args)
        except CredentialError as exc:
            problems.append(str(exc))
            return None

    if b.mqtt is not None:
        address = parse_mqtt_url(b.mqtt)
        if b.mqtt_password_file is not None:
            if env.get(PASSWORD_ENV):
                problems.append(f"mqtt_password_file and ${PASSWORD_ENV} both set: keep one")
            password = attempt(read_secret, b.mqtt_password_file, "mqtt_password_file")
        elif env.get(PASSWORD_ENV):
            password = env[PASSWORD_ENV]
        if b.mqtt_username is None and (b.mqtt_password_file is not None):
            problems.append("mqtt_password_file without mqtt_username: the broker needs both")
        if (
            b.mqtt_username is not None
            and password is None
            and b.mqtt_password_file is None
            and b.mqtt_cert_file is None
        ):
            problems.append(
                f"mqtt_username = {b.mqtt_username!r} without a password: set mqtt_password_file "
                f"(--mqtt-password-file) or ${PASSWORD_ENV}"
            )
        if address.tls:
            tls = attempt(tls_context, b.mqtt_ca_file, b.mqtt_cert_file, b.mqtt_key_file)
        elif password is not None and not is_loopback(address.host):
            problems.append(
                f"mqtt = {b.mqtt}: a password over plain mqtt:// to another machine travels in clear; "
                "use mqtts://"
            )
    if b.http is not None and b.http_token_file is not None:
        token = attempt(read_secret, b.http_token_file, "http_token_file")
        if token is not None and len(token) < MIN_TOKEN_CHARS:
            problems.append(
                f"http_token_file = {b.http_token_file}: token of {len(token)} characters, at least "
                f"{MIN_TOKEN_CHARS} needed (e.g. openssl rand -hex 32)"
            )
    if b.http is not None and b.http_cert_file is not None:
        http_tls = attempt(server_tls_context, b.http_cert_file, b.http_key_file)
    if problems:
        raise CredentialError("\n".join(problems))
    return Credentials(b.mqtt_username, password if b.mqtt is not None else None, tls, token, http_tls)
