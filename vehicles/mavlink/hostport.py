"""``HOST:PORT`` as typed on a command line -> (host, port), refused with a one-line reason naming the flag.

Every command line parses its addresses with :func:`parse_host_port` (``gcs serve --udp``,
``sim_vehicles spawn --out``, ``sim_vehicles proxy --listen/--to``, ``[gcs] forward``), so an
address is read, and refused, the same way everywhere.
"""

from __future__ import annotations

Address = tuple[str, int]


def parse_host_port(
    flag: str, text: str, *, allow_zero: bool = False, default_host: str | None = None
) -> Address:
    """``HOST:PORT`` (or ``PORT`` alone when there is a ``default_host``) -> (host, port).

    ``allow_zero``: port 0, "any free port", for an address this program listens on.  Raises
    ``ValueError`` with ``flag = 'text': reason``.
    """
    host, sep, port = text.rpartition(":")
    if not sep and default_host is not None:
        host = default_host
    elif not sep or not host:
        raise ValueError(f"{flag} = {text!r}: expected HOST:PORT")
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"{flag} = {text!r}: port {port!r} is not a number") from None
    lowest = 0 if allow_zero else 1
    if not lowest <= number <= 65535:
        raise ValueError(f"{flag} = {text!r}: port {number} is outside {lowest}..65535")
    return host, number
