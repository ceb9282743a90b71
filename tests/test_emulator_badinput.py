"""Bad input is dropped and counted, never crashes a vehicle and never stalls the others."""

from __future__ import annotations

import struct
import time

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
        other_before = client.seen.get((2, "ATTITUDE"), 0)
        t0 = time.monotonic()
        for _ in range(N // 10):
            for data in kinds.values():
                for _ in range(10):
                    client.send_raw(1, data)
            client.pump(0.01)
        # a good frame behind junk in the same datagram still gets through
        mark = client.mark()
        client.send_raw(1, b"\x00\x01junk" + good)
        assert client.wait("COMMAND_ACK", 1, pred=lambda m: m.command == 512, after=mark).result == 0
        # vehicle 1 still flies, vehicle 2 kept streaming at its rate (10 Hz simulated x 5)
        assert client.command(1, 400, 1) == 0
        client.pump(0.3)
        wall = time.monotonic() - t0
        other_rate = (client.seen[(2, "ATTITUDE")] - other_before) / wall
        assert other_rate > 0.6 * 50, f"vehicle 2 stalled: {other_rate:.0f} ATTITUDE/s"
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
