"""``sim_vehicles proxy``: the impairment proxy as a process (also ``python -m sim_vehicles.netem.cli``).

``sim_vehicles proxy --listen 127.0.0.1:P --to 127.0.0.1:Q [--loss 0.2] [--burst P:R[:LG:LB]]
[--reorder 0.1] [--reorder-gap-ms 100] [--duplicate 0.01] [--delay-ms 50 --jitter-ms 25]
[--outage START:DURATION ...] [--seed S] [--stats PATH]``

Every impairment flag sets both directions; ``--up-*`` (client -> server, i.e. vehicles -> GCS)
and ``--down-*`` (server -> client) override it for one.  A client is whoever sends to ``--listen``
first; the proxy then carries the server's answers back to it.  ``kill -USR1`` starts a total outage of
``--outage-on-signal`` seconds at once (for a test that wants one "mid-mission").  A bad flag is
one line per problem on stderr and exit status 2, before any socket is opened.  SIGINT/SIGTERM
stop it: counters on stdout (and in ``--stats``), exit 0.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from sim_vehicles.netem.impairment import Impairment, parse_burst, parse_outage
from sim_vehicles.netem.model import DOWN, UP, DirectionModel, stream
from sim_vehicles.netem.proxy import UdpProxy
from vehicles.mavlink.hostport import Address, parse_host_port

EXIT_CONFIG = 2

# flag name -> (Impairment field, conversion of the flag's text); ms flags become seconds
KNOBS: dict[str, tuple[str, Any]] = {
    "loss": ("loss", float),
    "burst": ("burst", parse_burst),
    "reorder": ("reorder", float),
    "reorder-gap-ms": ("reorder_gap_s", lambda s: float(s) / 1e3),
    "duplicate": ("duplicate", float),
    "delay-ms": ("delay_s", lambda s: float(s) / 1e3),
    "jitter-ms": ("jitter_s", lambda s: float(s) / 1e3),
    "outage": ("outages", parse_outage),
}
HELP = {
    "loss": "independent loss probability per datagram",
    "burst": "Gilbert-Elliott burst loss P:R[:LOSS_GOOD:LOSS_BAD] (P good->bad, R bad->good per datagram)",
    "reorder": "share of datagrams held back so later ones overtake them",
    "reorder-gap-ms": "how long a reordered datagram is held back (default 100)",
    "duplicate": "share of datagrams delivered twice",
    "delay-ms": "one-way delay",
    "jitter-ms": "delay spread, uniform in delay +- jitter (order kept)",
    "outage": "START:DURATION seconds after start: nothing passes (repeatable)",
}


def add_proxy_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--listen", required=True, metavar="HOST:PORT", help="where clients (vehicles) send; port 0 = any"
    )
    p.add_argument("--to", required=True, metavar="HOST:PORT", help="the server (GCS) the datagrams go to")
    p.add_argument("--seed", type=int, default=0, help="seed of the impairment (same seed, same decisions)")
    p.add_argument(
        "--outage-on-signal",
        type=float,
        default=5.0,
        metavar="SECONDS",
        help="length of the outage SIGUSR1 starts (default 5)",
    )
    p.add_argument("--stats", type=Path, help="write the counters of both directions as JSON on exit")
    for name, text in HELP.items():
        kw: dict[str, Any] = {"action": "append"} if name == "outage" else {}
        p.add_argument(f"--{name}", help=f"{text} (both directions)", metavar="V", **kw)
        for d, who in ((UP, "client -> server"), (DOWN, "server -> client")):
            p.add_argument(f"--{d}-{name}", help=f"{text}, {who} only", metavar="V", **kw)


def impairments(args: argparse.Namespace) -> tuple[dict[str, Impairment], list[str]]:
    """Both directions' impairments from the flags, and one line per problem."""
    problems: list[str] = []
    out: dict[str, Impairment] = {}
    for d in (UP, DOWN):
        fields: dict[str, Any] = {}
        for name, (key, convert) in KNOBS.items():
            attr = name.replace("-", "_")
            for flag, value in (
                (f"--{name}", getattr(args, attr)),
                (f"--{d}-{name}", getattr(args, f"{d}_{attr}")),
            ):
                if value is None:
                    continue
                converted = []
                for v in value if name == "outage" else [value]:
                    try:
                        converted.append(convert(v))
                    except (ValueError, ValidationError) as exc:
                        problems.append(f"{flag} = {v!r}: {_reason(exc)}")
                if len(converted) == (len(value) if name == "outage" else 1):
                    fields[key] = tuple(converted) if name == "outage" else converted[0]
        try:
            out[d] = Impairment(**fields)
        except ValidationError as exc:
            for err in exc.errors():
                msg = err["msg"].removeprefix("Value error, ")
                if err["loc"]:
                    where = ".".join(str(x) for x in err["loc"])
                    problems.append(f"{d} direction, {where} = {err.get('input')!r}: {msg}")
                else:
                    problems.append(f"{d} direction: {msg}")
    return out, sorted(set(problems), key=problems.index)


def _reason(exc: Exception) -> str:
    if isinstance(exc, ValidationError):
        e = exc.errors()[0]
        return f"{'.'.join(str(x) for x in e['loc'])} = {e.get('input')!r}: {e['msg']}"
    return str(exc).removeprefix(f"{exc.args[0].split(':')[0]}: ") if exc.args else str(exc)


def cmd_proxy(args: argparse.Namespace) -> int:
    problems: list[str] = []
    addresses: list[Address] = []
    for flag, text, zero in (("--listen", args.listen, True), ("--to", args.to, False)):
        try:
            addresses.append(parse_host_port(flag, text, allow_zero=zero))
        except ValueError as exc:
            problems.append(str(exc))
    imps, more = impairments(args)
    problems += more
    if args.outage_on_signal <= 0:
        problems.append(f"--outage-on-signal = {args.outage_on_signal}: must be > 0 seconds")
    if args.stats is not None and not args.stats.parent.is_dir():
        problems.append(f"--stats = {str(args.stats)!r}: no such directory")
    if problems:
        for line in problems:
            print(f"sim_vehicles proxy: {line}", file=sys.stderr)
        return EXIT_CONFIG
    listen, to = addresses
    up = DirectionModel(imps[UP], stream(args.seed, UP))
    down = DirectionModel(imps[DOWN], stream(args.seed, DOWN))
    try:
        return asyncio.run(_run(UdpProxy(listen, to, up, down, on_event=_say), args))
    except OSError as exc:
        print(
            f"sim_vehicles proxy: --listen {args.listen}: cannot listen: {exc.strerror or exc}",
            file=sys.stderr,
        )
        return EXIT_CONFIG


def _say(line: str) -> None:
    print(line, flush=True)


async def _run(proxy: UdpProxy, args: argparse.Namespace) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    loop.add_signal_handler(signal.SIGUSR1, proxy.start_outage, args.outage_on_signal)
    host, port = await proxy.start()
    _say(f"proxy: listening on udp {host}:{port} -> {proxy.to[0]}:{proxy.to[1]} seed {args.seed}")
    for d, model in proxy.models.items():
        _say(f"proxy: {d}: {model.impairment.model_dump(exclude_defaults=True) or 'perfect'}")
    try:
        await stop.wait()
    finally:
        proxy.close()
    stats = {d: asdict(m.stats) for d, m in proxy.models.items()}
    _say(f"proxy: stopped after {proxy.now():.1f} s: {json.dumps(stats)}")
    if args.stats is not None:
        args.stats.write_text(json.dumps(stats, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sim_vehicles proxy", description="UDP link impairment proxy")
    add_proxy_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return cmd_proxy(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
