"""Bad input is dropped and counted, never crashes a vehicle and never stalls the others."""

from __future__ import annotations

import itertools
import struct

import pytest

from sim_vehicles.testing import MavClient, spawn_fleet

pytestmark = pytest.mark.e2e

N = 150  # datagrams of each bad kind, sent in small bursts so the kernel drops none


def frame_v2(msgid: int, payload: bytes, incompat: int = 0, crc: int = 0x1234) -> bytes:
    header = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), incompat, 0, 0, 255, 190, msgid & 0xFFFF, msgid >> 16
    )
    return header + payload + struct.pack("<H", crc)


def test_bad_input_is_dropped_and_counted(tmp_path):
    client = MavClient()
    with spawn_fleet("--out", client.out, "--speedup", "5", tmp=tmp_path, count=2) as proc:
        client.wait_heartbeats({1, 2})
        mav = client.mav
        good = mav.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0).pack(mav)
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        kinds = {
            "dropped_garbage": bytes(range(0x20, 0x7F)),  # no 0xFD/0xFE inside: one run of junk
            "dropped_truncated": good[:-3],
            "dropped_bad_crc": bytes(bad_crc),
            "dropped_unknown": frame_v2(60000, b"\x01\x02\x03"),
            "dropped_malformed": frame_v2(0, bytes(9), incompat=0x02),  # an incompat flag nobody knows
            "dropped_other_system": mav.command_long_encode(99, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav),
        }
        other_before = client.mark()
        for _ in range(N // 10):
            for data in kinds.values():
                for _ in range(10):
                    client.send_raw(1, data)
            client.pump(0.01)
        # a good frame behind junk in the same datagram still gets through
        mark = client.mark()
        client.send_raw(1, b"\x00\x01junk" + good)
        assert client.wait("COMMAND_ACK", 1, pred=lambda m: m.command == 512, after=mark).result == 0
        # vehicle 1 still flies, vehicle 2 kept streaming at its rate (10 Hz simulated) without a gap
        assert client.command(1, 400, 1) == 0
        client.latest("ATTITUDE", 2)
        two = [
            m.time_boot_ms
            for n, m in client.inbox
            if n > other_before and m.get_type() == "ATTITUDE" and m.get_srcSystem() == 2
        ]
        span = (two[-1] - two[0]) / 1000.0
        assert span > 0 and (len(two) - 1) / span > 0.8 * 10, (
            f"vehicle 2 streamed at {(len(two) - 1) / span:.1f} Hz"
        )
        gaps = [b - a for a, b in itertools.pairwise(two)]
        assert max(gaps) <= 300, f"vehicle 2's ATTITUDE stopped for {max(gaps)} simulated ms"
        assert proc.stop() == 0
    client.close()
    assert "Traceback" not in proc.stderr
    stats = proc.stats()["vehicles"]
    one, two = stats["1"], stats["2"]
    for kind in kinds:
        expected = N + (1 if kind == "dropped_garbage" else 0)  # + the junk before the good frame
        assert one[kind] == expected, (kind, one[kind])
        assert two[kind] == 0
    assert one["rx_messages"] >= 2 and two["dropped_other_system"] == 0


def test_mavlink1_frames_counted(tmp_path):
    old = MavClient(sysid=251, mavlink1=True)
    with spawn_fleet("--out", old.out, "--speedup", "5", tmp=tmp_path, count=1) as proc:
        old.wait_heartbeats({1})
        for _ in range(3):
            old.heartbeat(1)
        assert old.command(1, 512, 148) == 0
        proc.stop()
    old.close()
    counters = proc.stats()["vehicles"]["1"]
    assert counters["rx_mavlink1"] == 4 and counters["dropped_bad_crc"] == 0
