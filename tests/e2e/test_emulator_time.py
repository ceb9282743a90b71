"""A stall of the emulator dilates its simulated time: it does not skip it, so no failsafe fires for it.

A stall of the whole machine, as a busy CI host makes one: the fleet process is stopped (SIGSTOP)
for longer than its offboard-loss timeout in simulated time, and the client streams nothing
meanwhile (it is stalled too).  After SIGCONT the world advances one step and the stream resumes, so
the vehicle stays in OFFBOARD.  A clock that caught up would run the missed simulated seconds in a
burst in which nobody can answer, and drop the vehicle to HOLD for a silence nobody saw.
"""

from __future__ import annotations

import math
import os
import signal

import pytest
from emulator_harness import emulator_config, flying

from sim_vehicles.testing import OFFBOARD_MODE, MavClient, local_setpoint, stream_until, take_off

pytestmark = pytest.mark.e2e

SPEEDUP = 2.0
LOSS_S = 3.0  # COM_OF_LOSS_T, simulated: 1.5 s of wall time for the client's own hiccups at x2
STALL_S = 4.0  # wall seconds the emulator is stopped: 8 simulated seconds at x2, well over LOSS_S
EMULATOR = {"max_speed_up": 10.0, "offboard_loss_timeout": LOSS_S, "datalink_loss_action": 0}


def test_a_stalled_emulator_dilates_time_and_keeps_offboard(tmp_path):
    client = MavClient()
    with flying(tmp_path, client, emulator_config(tmp_path, EMULATOR), SPEEDUP, 1) as proc:
        take_off(client, 1, 10.0)
        here = client.latest("LOCAL_POSITION_NED", 1)

        def make():
            return local_setpoint(client, 1, here.x, here.y, -12.0)

        m0 = client.mark()
        stream_until(client, 1, make, lambda: client.received > m0 + 5)
        client.send(1, make())
        assert client.command(1, 176, 1, 6, 0) == 0, "OFFBOARD refused"
        stream_until(client, 1, make, lambda: client.last("HEARTBEAT", 1).custom_mode == OFFBOARD_MODE)
        before = client.latest("SYSTEM_TIME", 1).time_boot_ms

        # the whole machine stalls: the emulator is stopped and the client sends nothing meanwhile
        os.kill(proc.proc.pid, signal.SIGSTOP)
        try:
            client.pump(STALL_S)  # the stall itself (nothing is awaited here)
        finally:
            os.kill(proc.proc.pid, signal.SIGCONT)
        # the first telemetry after the stall: simulated time moved by about one world step, not by 8 s
        mark = client.mark()
        after = client.wait("SYSTEM_TIME", 1, after=mark).time_boot_ms
        stream_until(client, 1, make, lambda: client.last("HEARTBEAT", 1) is not None, timeout=30)
        # keep streaming for two loss timeouts of simulated time: still OFFBOARD all along
        t_end = client.latest("SYSTEM_TIME", 1).time_boot_ms + 2 * LOSS_S * 1000

        def done():
            hb = client.last("HEARTBEAT", 1)
            assert hb.custom_mode == OFFBOARD_MODE, (
                f"left OFFBOARD after the stall: custom_mode {hb.custom_mode:#x}"
            )
            return client.last("SYSTEM_TIME", 1).time_boot_ms > t_end

        stream_until(client, 1, make, done, timeout=60)
        texts = client.statustexts(1, after=mark)
        assert not [t for t in texts if "offboard" in t.lower() or "failsafe" in t.lower()], texts
        code = proc.stop()
    client.close()
    assert code == 0
    assert after - before < 0.5 * LOSS_S * 1000 + 1000, (
        f"simulated time jumped by {after - before} ms over the stall"
    )
    stats = proc.stats()
    assert stats["dilations"] >= 1 and stats["dilated_wall_s"] >= 0.9 * STALL_S, stats
    assert stats["effective_speed"] < SPEEDUP and stats["speedup"] == SPEEDUP
    assert math.isclose(stats["sim_time"], stats["ticks"] * 0.05, rel_tol=1e-9)
