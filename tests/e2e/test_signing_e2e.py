"""End to end with signing on: ``gcs keygen``, ``gcs serve --signing-key``, ``sim_vehicles spawn --signing-key``
and a hostile third process (``tests/support/mav_attacker.py``), all real processes on loopback UDP.

The attacker sends unsigned frames, frames signed with a wrong key, the same from each vehicle's
own address (forged with a raw socket) and genuine frames replayed from the GCS's tlog -- to the
GCS as the vehicles, and as the GCS to the vehicles (LAND, forced DISARM, mode changes).  The
mission must not notice: exit 0, every step flown, no vehicle lost, each vehicle in OFFBOARD
without a break from the first offboard tick to the last; and every kind of attack is counted in
summary.json and in the emulator's stats.  A separate emulator-only test shows an unsigned ARM
refused and a signed one obeyed, and key provisioning with SETUP_SIGNING over a trusted link.
"""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from serve_harness import DEMO, ENV, fleet, gcs_serve, read_truth
from waiting import until

from vehicles.mavlink.dialect import load
from vehicles.mavlink.signing import Signing, Verdict, load_key

pytestmark = pytest.mark.e2e

HERE = Path(__file__).resolve().parents[1] / "support"
STEPS = 4
PORT = re.compile(r"sysid (\d+) on udp 127\.0\.0\.1:(\d+)")
d = load()


def keygen(path: Path) -> bytes:
    subprocess.run(
        [sys.executable, "-m", "gcs.cli", "keygen", str(path)],
        check=True,
        env=ENV,
        capture_output=True,
        timeout=60,
    )
    return load_key(path)


def vehicle_ports(lines: list[str]) -> dict[int, int]:
    return {int(m.group(1)): int(m.group(2)) for line in lines if (m := PORT.search(line))}


def roomy_config(path: Path) -> Path:
    """The demo with setpoint and offboard-loss timeouts 10x the scheduling jitter of a loaded 2-core machine.

    At --speedup 10 the demo's 1 s setpoint expiry is 0.1 s of wall time; under CI load a stall that long
    happens without any attack.  What is tested is that the attack changes nothing, so a stall must not.
    """
    text = DEMO.read_text()
    # serve_harness.DEMO already has them (TEST_TIMERS: offboard loss 30 s, setpoint expiry 10 s, the failsafe
    # policy alike); check rather than assume.
    for needed in (
        "offboard_loss_timeout = 30.0",
        "setpoint_expiry_s = 10.0",
        "offboard_loss_timeout_s = 30.0",
    ):
        assert needed in text, needed
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    root = tmp_path_factory.mktemp("signed")
    key_path = root / "fleet.key"
    key = keygen(key_path)
    logs = root / "gcs"
    config = roomy_config(root / "roomy.toml")
    with (
        gcs_serve(logs, "--steps", str(STEPS), "--signing-key", str(key_path), config=config) as gcs,
        fleet(
            "--count",
            "3",
            "--speedup",
            "10",
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--signing-key",
            str(key_path),
            "--stats",
            str(root / "fleet.json"),
            "--truth-log",
            str(root / "truth.jsonl"),
            config=config,
        ) as f,
    ):
        ports = vehicle_ports(f.lines)
        assert sorted(ports) == [1, 2, 3], f.lines
        gcs.wait_for_record("step", timeout=120)  # flying the plan: now attack
        attack = subprocess.run(
            [
                sys.executable,
                str(HERE / "mav_attacker.py"),
                "--gcs",
                f"127.0.0.1:{gcs.port}",
                *[f"--vehicle={s}:{p}" for s, p in ports.items()],
                "--tlog",
                str(logs / "mission.tlog"),
                "--seconds",
                "6",
                "--report",
                str(root / "attack.json"),
            ],
            env=ENV,
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert attack.returncode == 0, attack.stderr
        code = gcs.wait(timeout=240)
    summary = json.loads((logs / "summary.json").read_text())
    return {
        "code": code,
        "gcs": gcs,
        "summary": summary,
        "key": key,
        "root": root,
        "attack": json.loads((root / "attack.json").read_text()),
        "fleet": json.loads((root / "fleet.json").read_text()),
    }


def test_the_attacked_mission_is_flown_to_the_end_and_exits_0(attacked):
    s, gcs = attacked["summary"], attacked["gcs"]
    assert attacked["code"] == 0, gcs.stdout + gcs.stderr[-3000:]
    assert s["steps"] == STEPS and s["lost"] == [] and sorted(s["vehicles"]) == [1, 2, 3]
    assert s["setpoints_expired"] == 0


def test_every_kind_of_attack_is_counted_in_summary_json(attacked):
    link, sent = attacked["summary"]["link"], attacked["attack"]
    assert link["signing_enabled"] is True
    assert sent["captured"] > 0 and sent["captured_gcs"] > 0 and sent["raw_socket"] is True  # all its parts
    assert (
        link["rejected_unsigned"] > 0 and link["rejected_bad_signature"] > 0 and link["rejected_replay"] > 0
    )
    # 4 of the 5 unsigned frames per round are refused (RADIO_STATUS is the allowed exception);
    # more were refused than came from the attacker's own port: the forged-source ones arrived too.
    from_own_port = sent["unsigned"] * 4 // 5
    assert link["rejected_unsigned"] > from_own_port
    assert link["rejected_bad_signature"] > sent["wrong_key"] * 0.9
    assert link["unsigned_allowed"] > 0
    assert link["dropped_hijack"] == 0  # nothing forged got as far as disputing a vehicle's address
    assert attacked["summary"]["roster"]["blocked"] == {}
    assert link["verified"] > 1000 and link["unverified"] == 0


def test_the_vehicles_refused_every_forged_command(attacked):
    stats = attacked["fleet"]["vehicles"]
    for sysid in ("1", "2", "3"):
        c = stats[sysid]
        assert c["rejected_unsigned"] > 0 and c["rejected_bad_signature"] > 0 and c["rejected_replay"] > 0, c
        assert c["verified"] > 0 and c["setup_signing_accepted"] == 0
    _, ticks = read_truth(attacked["root"] / "truth.jsonl")
    for slot in range(3):
        modes = [r["vehicles"][slot]["mode"] for r in ticks]
        first, last = modes.index("OFFBOARD"), len(modes) - 1 - modes[::-1].index("OFFBOARD")
        assert set(modes[first : last + 1]) == {"OFFBOARD"}, f"slot {slot}: left OFFBOARD mid-mission"
        armed = [r["vehicles"][slot]["armed"] for r in ticks[first : last + 1]]
        assert all(armed), f"slot {slot}: disarmed mid-mission"


def test_the_tlog_holds_only_verified_vehicle_frames_and_no_key(attacked):
    root, key = attacked["root"], attacked["key"]
    data = (root / "gcs" / "mission.tlog").read_bytes()
    assert key not in data and key.hex().encode() not in data
    i = n = 0
    while i + 8 < len(data):
        i += 8
        size = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        frame = data[i : i + size]
        i += size
        if frame[5] == 255:
            continue  # ours
        n += 1
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        if msgid == 109:
            continue  # RADIO_STATUS: the allowed unsigned exception
        assert frame[2] & 1, "an unsigned vehicle frame reached the tlog"
    assert n > 1000
    log_text = (root / "gcs" / "gcs.log").read_text()
    assert key.hex() not in log_text


# ------------------------------------------------------------------ the emulator on its own
class _Rx(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.parser = d.MAVLink(None)
        self.parser.robust_parsing = True
        self.messages: list = []

    def datagram_received(self, data: bytes, addr) -> None:
        self.messages.extend(m for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA")


async def _arm_attempts(port: int, key: bytes) -> dict:
    """Unsigned ARM, wrong-key ARM, then a signed ARM; returns the ACKs and the armed state seen."""
    loop = asyncio.get_running_loop()
    transport, rx = await loop.create_datagram_endpoint(_Rx, local_addr=("127.0.0.1", 0))
    vehicle = ("127.0.0.1", port)

    def sender(k: bytes | None):
        mav = d.MAVLink(None, srcSystem=255, srcComponent=190)
        s = Signing(k)
        s.attach(mav)

        def send(msg) -> None:
            s.prepare(mav)
            transport.sendto(bytes(msg.pack(mav)), vehicle)
            mav.seq = (mav.seq + 1) % 256

        return send

    good, bad, plain = sender(key), sender(bytes(range(50, 82))), sender(None)
    arm = d.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    try:
        good(d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # a verified frame: now we are a peer
        await until(lambda: any(m.get_type() == "HEARTBEAT" for m in rx.messages), "the vehicle's heartbeat")
        plain(arm)
        bad(arm)
        good(d.MAVLink_command_long_message(1, 1, 511, 0, 33, 1e6, 0, 0, 0, 0, 0))  # a barrier: its ACK
        await until(
            lambda: any(m.get_type() == "COMMAND_ACK" and m.command == 511 for m in rx.messages),
            "the ACK of the signed barrier command",
        )
        refused_acks = [m for m in rx.messages if m.get_type() == "COMMAND_ACK" and m.command == 400]
        armed_before = any(m.get_type() == "HEARTBEAT" and m.base_mode & 128 for m in rx.messages)
        good(arm)
        await until(
            lambda: any(m.get_type() == "COMMAND_ACK" and m.command == 400 for m in rx.messages),
            "the ACK of the signed ARM",
        )
        ack = next(m for m in rx.messages if m.get_type() == "COMMAND_ACK" and m.command == 400)
        checker = Signing(key)
        verdicts = {checker.check(bytes(m.get_msgbuf())) for m in rx.messages[-5:]}
        return {
            "refused_acks": refused_acks,
            "armed_before": armed_before,
            "ack": ack.result,
            "verdicts": verdicts,
        }
    finally:
        transport.close()


def test_emulator_refuses_an_unsigned_arm_and_obeys_a_signed_one(tmp_path):
    key_path = tmp_path / "k.key"
    key = keygen(key_path)
    with fleet(
        "--count",
        "1",
        "--out",
        "127.0.0.1:9",
        "--signing-key",
        str(key_path),
        "--stats",
        str(tmp_path / "stats.json"),
    ) as f:
        port = vehicle_ports(f.lines)[1]
        got = asyncio.run(asyncio.wait_for(_arm_attempts(port, key), 90))
    assert got["refused_acks"] == [] and not got["armed_before"]  # silence: not even a DENIED
    assert got["ack"] == 0 and got["verdicts"] == {Verdict.VERIFIED}
    c = json.loads((tmp_path / "stats.json").read_text())["vehicles"]["1"]
    assert c["rejected_unsigned"] == 1 and c["rejected_bad_signature"] == 1


def test_setup_signing_provisions_only_over_a_link_marked_trusted(tmp_path):
    key_path = tmp_path / "k.key"
    key = keygen(key_path)
    cli = [
        sys.executable,
        "-m",
        "gcs.cli",
        "provision-signing",
        "--signing-key",
        str(key_path),
        "--sysid",
        "1",
    ]
    with fleet("--count", "1", "--out", "127.0.0.1:9", "--stats", str(tmp_path / "plain.json")) as f:
        port = vehicle_ports(f.lines)[1]
        refused = subprocess.run(
            [*cli, "--vehicle", f"127.0.0.1:{port}"],
            env=ENV,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert refused.returncode == 2 and "--trusted-link" in refused.stderr
        untrusted = subprocess.run(
            [*cli, "--vehicle", f"127.0.0.1:{port}", "--trusted-link"],
            env=ENV,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert untrusted.returncode == 1  # the vehicle does not trust its UDP links: refused, key not taken
    plain = json.loads((tmp_path / "plain.json").read_text())["vehicles"]["1"]
    assert plain["rejected_setup_signing"] >= 1 and plain["setup_signing_accepted"] == 0
    with fleet(
        "--count",
        "1",
        "--out",
        "127.0.0.1:9",
        "--trust-setup-signing",
        "--stats",
        str(tmp_path / "trusted.json"),
    ) as f:
        port = vehicle_ports(f.lines)[1]
        done = subprocess.run(
            [*cli, "--vehicle", f"127.0.0.1:{port}", "--trusted-link"],
            env=ENV,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert done.returncode == 0, done.stderr
        assert key.hex() not in done.stdout + done.stderr
        got = asyncio.run(asyncio.wait_for(_arm_attempts(port, key), 90))  # now signed: unsigned ARM refused
    assert got["refused_acks"] == [] and got["ack"] == 0
    trusted = json.loads((tmp_path / "trusted.json").read_text())["vehicles"]["1"]
    assert trusted["setup_signing_accepted"] >= 1 and trusted["rejected_unsigned"] >= 1
    lines = "".join(f.lines)
    assert key.hex() not in lines


def test_unusable_keys_are_refused_before_anything_flies(tmp_path):
    readable = tmp_path / "readable.key"
    readable.write_text("ab" * 32)
    readable.chmod(0o644)
    short = tmp_path / "short.key"
    short.write_text("abcd")
    short.chmod(0o600)
    for key, why in (
        (tmp_path / "missing.key", "cannot read"),
        (readable, "chmod 600"),
        (short, "expected 64 hex digits"),
    ):
        logs = tmp_path / f"logs-{key.stem}"
        serve = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs.cli",
                "serve",
                "--config",
                str(DEMO),
                "--udp",
                "127.0.0.1:0",
                "--log-dir",
                str(logs),
                "--signing-key",
                str(key),
            ],
            env=ENV,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert serve.returncode == 2 and why in serve.stderr and len(serve.stderr.strip().splitlines()) == 1
        assert not logs.exists()
        spawn = subprocess.run(
            [
                sys.executable,
                "-m",
                "sim_vehicles.cli",
                "spawn",
                "--config",
                str(DEMO),
                "--count",
                "1",
                "--signing-key",
                str(key),
            ],
            env=ENV,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert spawn.returncode == 2 and why in spawn.stderr, spawn.stderr
