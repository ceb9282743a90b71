"""What the relief tests share: the field with its pads clear of the hover points, the emulator's packs, and
the bars held from the emulator's ground truth (a battery floor, the separation, everyone down at the end)."""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Iterator

from serve_harness import DEMO, FleetProc, fleet, min_separation, read_truth

from gcs.config import load_config

SPEEDUP = "10"
BATTERY = ("--battery-minutes", "4", "--battery-swap-seconds", "20")


def relief_config(tmp_path):
    """The tests' demo field with the pads in a row near the south-west corner, clear of every node's hover points
    (at the field's centre they would lie under the root: returns and take-offs would wait on the vehicles above;
    the GCS warns about that)."""
    path = tmp_path / "relief.toml"
    path.write_text(DEMO.read_text().replace("[emulator]\n", "[emulator]\nspawn_x = 5.0\nspawn_y = 5.0\n", 1))
    return path


def battery_floor(ticks: list[dict]) -> float:
    """The lowest true battery of any airborne vehicle over the whole truth log."""
    return min(
        (v["battery"] for r in ticks for v in r["vehicles"] if v["pos"][2] > 0.5 and "battery" in v),
        default=1.0,
    )


def caught_out(gcs, resumed_wall: float) -> set[int]:
    """Vehicles the resumed GCS sent home (or down) at once: what the outage left of their packs."""
    return {
        r["sysid"]
        for r in gcs.records()
        if r.get("kind") in ("battery_return", "battery_land")
        and resumed_wall <= r["wall"] <= resumed_wall + 5.0
    }


def check_truth(
    truth, relief: dict, away: tuple[float, float] | None = None, caught: set[int] = frozenset()
) -> None:
    """The relief's bars from the ground truth.  ``away`` (wall times): while the GCS was dead the autopilots
    fly on their own failsafes (HOLD, then LAND on a low pack: from the root, 104 m up, a 4-minute pack may
    run flat on the way down), and a vehicle the GCS finds in the air on a drained pack flies home on what is
    left -- so from the crash until those are down the battery bar is not the GCS's to keep."""
    cfg = load_config(DEMO)  # (the relief config differs only in where the pads are)
    _, ticks = read_truth(truth)
    if away is not None:  # ... until the vehicles it found in the air are down: they were caught out by it
        first = next((r for r in ticks if r["wall"] >= away[1]), None)
        up = (
            {v["sysid"] for v in first["vehicles"] if v["pos"][2] > 0.5} & caught
            if first is not None
            else set()
        )
        for r in ticks:
            if r["wall"] >= away[1] and up:
                up -= {v["sysid"] for v in r["vehicles"] if v["pos"][2] <= 0.5 and not v["armed"]}
                away = (away[0], r["wall"])
    ours = [r for r in ticks if away is None or not away[0] <= r["wall"] <= away[1]]
    floor = battery_floor(ours)
    assert floor >= cfg.gcs.battery_reserve - 0.05, (
        f"an airborne vehicle's battery fell to {floor:.0%} ({relief})"
    )
    sep = min_separation(ticks)
    assert sep >= cfg.gcs.separation_m, f"separation {sep:.2f} m"
    last = ticks[-1]["vehicles"]
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in last), last


@contextlib.contextmanager
def relief_fleet(tmp_path, count: int) -> Iterator[tuple[FleetProc, int, object]]:
    """``count`` emulated vehicles on 4-minute packs at x10, sending to a UDP port chosen now, before any GCS
    listens there (a GCS killed and started again must find them on the same port): (fleet, port, config)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = relief_config(tmp_path)
    with fleet(
        "--count",
        str(count),
        "--speedup",
        SPEEDUP,
        *BATTERY,
        "--out",
        f"127.0.0.1:{port}",
        "--truth-log",
        str(tmp_path / "truth.jsonl"),
        config=config,
    ) as f:
        yield f, port, config
