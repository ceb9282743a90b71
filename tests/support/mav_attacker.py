"""A hostile third process for the signing end-to-end test: ``python tests/support/mav_attacker.py --gcs ... ``.

It does what someone on the network could do to a signed mission, in rounds until ``--seconds``:

* unsigned frames as each vehicle's sysid (HEARTBEAT, a false GLOBAL_POSITION_INT, EXTENDED_SYS_STATE
  "on ground", COMMAND_ACK) to the GCS, and unsigned LAND/DISARM/ARM commands to every vehicle;
* the same, signed with a wrong key;
* the same again *from the vehicle's own address* (a raw socket forges the UDP source; needs
  root/CAP_NET_RAW, which the report says it had or not);
* genuine frames captured from the GCS's tlog, replayed to the GCS from our port and from the
  vehicle's address, and the GCS's own signed commands replayed to every vehicle (a replay: right
  key, old timestamp).

It writes what it sent as JSON to ``--report``.  Real sockets on 127.0.0.1 only.
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import sys
import time
from pathlib import Path

from vehicles.mavlink.dialect import load
from vehicles.mavlink.signing import Signing

d = load()


def udp_ip_packet(src: tuple[str, int], dst: tuple[str, int], payload: bytes) -> bytes:
    """IPv4 + UDP with a forged source; the kernel fills in the IP checksum, length and id (IP_HDRINCL)."""
    udp = struct.pack("!HHHH", src[1], dst[1], 8 + len(payload), 0) + payload  # checksum 0: none (IPv4)
    ip = struct.pack(
        "!BBHHHBBH4s4s",
        0x45,
        0,
        20 + len(udp),
        0,
        0,
        64,
        socket.IPPROTO_UDP,
        0,
        socket.inet_aton(src[0]),
        socket.inet_aton(dst[0]),
    )
    return ip + udp


class Forger:
    """Packs frames as a given sysid, unsigned or signed with a given (wrong) key."""

    def __init__(self, sysid: int, key: bytes | None, compid: int = 1) -> None:
        self.mav = d.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signing = Signing(key)
        self.signing.attach(self.mav)

    def pack(self, msg) -> bytes:
        self.signing.prepare(self.mav)
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf


def to_gcs_frames(f: Forger, sysid: int) -> list[bytes]:
    return [
        f.pack(d.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)),
        f.pack(d.MAVLink_global_position_int_message(1000, 0, 0, 0, -50_000, 0, 0, 0, 0)),
        f.pack(d.MAVLink_extended_sys_state_message(0, 1)),
        f.pack(d.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190)),
        f.pack(d.MAVLink_radio_status_message(1, 1, 1, 1, 1, 0, 0)),
    ]


def to_vehicle_frames(f: Forger, sysid: int) -> list[bytes]:
    return [
        f.pack(d.MAVLink_command_long_message(sysid, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0)),  # LAND
        f.pack(d.MAVLink_command_long_message(sysid, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)),  # forced DISARM
        f.pack(d.MAVLink_set_mode_message(sysid, 1, 4 << 16)),
    ]


def captured(tlog: Path, sysids: set[int], limit: int = 50) -> list[bytes]:
    """Genuine signed frames the vehicles sent, read back from the GCS's tlog (what a sniffer would hold)."""
    out: list[bytes] = []
    parser = d.MAVLink(None)
    parser.robust_parsing = True
    data = tlog.read_bytes()
    i = 0
    while i + 8 < len(data) and len(out) < limit:
        i += 8  # timestamp
        if data[i] != 0xFD or i + 3 > len(data):
            break
        n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        frame = data[i : i + n]
        i += n
        if frame[5] in sysids and frame[2] & 1:
            out.append(bytes(frame))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--gcs", required=True)
    p.add_argument("--vehicle", action="append", required=True, metavar="SYSID:PORT")
    p.add_argument("--tlog", type=Path, required=True)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--report", type=Path, required=True)
    a = p.parse_args(argv)
    gh, gp = a.gcs.rsplit(":", 1)
    gcs = (gh, int(gp))
    vehicles = {int(s): ("127.0.0.1", int(port)) for s, port in (v.split(":") for v in a.vehicle)}
    wrong = bytes(range(7, 39))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        raw = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW)
        raw.setsockopt(socket.IPPROTO_IP, socket.IP_HDRINCL, 1)
    except PermissionError:
        raw = None
    sent = {
        "unsigned": 0,
        "wrong_key": 0,
        "forged_source": 0,
        "replayed": 0,
        "to_vehicles": 0,
        "raw_socket": raw is not None,
    }
    forgers = {s: (Forger(s, None), Forger(s, wrong)) for s in vehicles}
    gcs_forgers = (Forger(255, None, 190), Forger(255, wrong, 190))
    replay = captured(a.tlog, set(vehicles))
    replay_gcs = captured(a.tlog, {255})  # the GCS's own signed commands, for the vehicles
    sent["captured"] = len(replay)
    sent["captured_gcs"] = len(replay_gcs)
    sent["replayed_to_vehicles"] = 0
    end = time.monotonic() + a.seconds
    while time.monotonic() < end:
        for sysid, vaddr in vehicles.items():
            for kind, f in zip(("unsigned", "wrong_key"), forgers[sysid]):
                for frame in to_gcs_frames(f, sysid):
                    sock.sendto(frame, gcs)
                    sent[kind] += 1
                    if raw is not None:
                        raw.sendto(udp_ip_packet(vaddr, gcs, frame), gcs)
                        sent["forged_source"] += 1
            for f in gcs_forgers:
                for frame in to_vehicle_frames(f, sysid):
                    sock.sendto(frame, vaddr)
                    sent["to_vehicles"] += 1
        for frame in replay:
            sock.sendto(frame, gcs)
            sent["replayed"] += 1
            if raw is not None:
                sysid = frame[5]
                raw.sendto(udp_ip_packet(vehicles[sysid], gcs, frame), gcs)
                sent["replayed"] += 1
        for frame in replay_gcs:
            for vaddr in vehicles.values():
                sock.sendto(frame, vaddr)
                sent["replayed_to_vehicles"] += 1
        time.sleep(0.05)  # pacing of the attack, not synchronisation: about 20 rounds a second
    a.report.write_text(json.dumps(sent))
    return 0


if __name__ == "__main__":
    sys.exit(main())
