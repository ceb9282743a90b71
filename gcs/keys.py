"""Signing keys on the GCS side: ``gcs keygen FILE``, ``gcs provision-signing``, and the link's Signing.

Why provisioning is its own command, refused by default: SETUP_SIGNING carries the 32-byte key in
clear.  MAVLink says to send it only over a secure link (PX4 takes it over USB only), so the
command does nothing unless the operator states that the link is trusted (``--trusted-link``):
a cable, or a network nobody else can reach.  ``gcs serve`` never sends SETUP_SIGNING at all.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

from gcs.config_gcs import GcsConfig
from vehicles.core.config import ConfigError
from vehicles.mavlink.signing import (
    Signing,
    SigningError,
    Verdict,
    generate_key,
    load_key,
    message_ids,
    state_path_for,
)
from vehicles.protocols import deadlines

PROVISION_ATTEMPTS = 5
PROVISION_WAIT_S = 1.0  # per attempt: the vehicle answers with its next (now signed) frame


def signing_from_config(g: GcsConfig, dialect: ModuleType) -> Signing:
    """The GCS link's signing from ``[gcs.signing]``; a bad key or state file is a config error (exit 2)."""
    s = g.signing
    if s.key_file is None:
        return Signing(None)
    try:
        key_path = Path(s.key_file)
        key = load_key(key_path)
        state = Path(s.state_file) if s.state_file else state_path_for(key_path, g.sysid)
        return Signing(key, allow_unsigned=message_ids(dialect, s.allow_unsigned), state_path=state)
    except SigningError as exc:
        raise ConfigError(str(exc)) from None


# ------------------------------------------------------------------------ gcs keygen
def add_keygen(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("keygen", help="write a new MAVLink 2 signing key (32 random bytes, mode 0600)")
    p.add_argument("file", type=Path, help="where to write it; an existing file is never overwritten")
    p.set_defaults(handler=cmd_keygen)


def cmd_keygen(args: argparse.Namespace) -> int:
    try:
        generate_key(args.file)
    except SigningError as exc:
        raise ConfigError(str(exc)) from None
    print(
        f"gcs keygen: wrote a new signing key to {args.file} (mode 0600); give it to the vehicles over a "
        f"trusted link only (gcs provision-signing, or copy the file)"
    )
    return 0


# ------------------------------------------------------------------------ gcs provision-signing
def add_provision(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "provision-signing",
        help="send SETUP_SIGNING (the key, in clear) to one vehicle over a link you mark trusted",
    )
    p.add_argument(
        "--signing-key", type=Path, required=True, metavar="FILE", help="the key (gcs keygen FILE)"
    )
    p.add_argument("--vehicle", required=True, metavar="HOST:PORT", help="the vehicle's MAVLink address")
    p.add_argument("--sysid", type=int, required=True, help="the vehicle's system id")
    p.add_argument(
        "--trusted-link",
        action="store_true",
        help="this link is a cable or a network only you can reach (required: the key crosses it in clear)",
    )
    p.set_defaults(handler=cmd_provision)


def _address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ConfigError(f"--vehicle = {text!r}: expected HOST:PORT with PORT in 1..65535")
    return host, int(port)


def cmd_provision(args: argparse.Namespace) -> int:
    problems = []
    if not args.trusted_link:
        problems.append(
            f"--vehicle {args.vehicle}: SETUP_SIGNING sends the key in clear; refusing to send it over "
            f"a network link unless you pass --trusted-link (a cable, or a network only you reach)"
        )
    if not 1 <= args.sysid <= 254:
        problems.append(f"--sysid = {args.sysid}: must be in 1..254")
    try:
        address = _address(args.vehicle)
    except ConfigError as exc:
        problems.append(str(exc))
    try:
        key = load_key(args.signing_key)
    except SigningError as exc:
        problems.append(str(exc))
    if problems:
        raise ConfigError("\n".join(problems))
    ok = asyncio.run(provision(key, address, args.sysid))
    if ok:
        print(f"gcs provision-signing: sysid {args.sysid} at {args.vehicle} now signs with the key")
        return 0
    print(
        f"gcs provision-signing: no frame signed with the key came back from sysid {args.sysid} at "
        f"{args.vehicle} (does it accept SETUP_SIGNING on this link?)",
        file=sys.stderr,
    )
    return 1


class _Collect(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.datagrams: asyncio.Queue[tuple[bytes, Any]] = asyncio.Queue(maxsize=1000)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        if not self.datagrams.full():
            self.datagrams.put_nowait((data, addr))


async def provision(key: bytes, address: tuple[str, int], sysid: int, gcs_sysid: int = 255) -> bool:
    """Send SETUP_SIGNING to ``address`` until a frame of ``sysid`` verified with ``key`` comes back."""
    from vehicles.mavlink.link import open_dialect

    d = open_dialect()
    signing = Signing(key)
    mav = d.MAVLink(None, srcSystem=gcs_sysid, srcComponent=190)  # unsigned: the vehicle has no key yet
    parser = d.MAVLink(None)
    parser.robust_parsing = True
    loop = asyncio.get_running_loop()
    transport, proto = await loop.create_datagram_endpoint(
        _Collect, local_addr=("127.0.0.1", 0) if address[0].startswith("127.") else ("0.0.0.0", 0)
    )
    try:
        for _ in range(PROVISION_ATTEMPTS):
            frame = bytes(signing.setup_signing_message(d, sysid, 1).pack(mav))
            mav.seq = (mav.seq + 1) % 256
            transport.sendto(frame, address)
            end = time.monotonic() + PROVISION_WAIT_S
            while (left := end - time.monotonic()) > 0:
                try:
                    data, _ = await deadlines.wait_for(proto.datagrams.get(), left)
                except TimeoutError:
                    break
                for m in parser.parse_buffer(data) or []:
                    if (
                        m.get_type() != "BAD_DATA"
                        and m.get_srcSystem() == sysid
                        and signing.check(bytes(m.get_msgbuf())) is Verdict.VERIFIED
                    ):
                        return True
        return False
    finally:
        transport.close()
