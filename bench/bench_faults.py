"""Bench: what each loss level costs in g -- the demo mission through the impairment proxy.

For every seed: one mission straight to the GCS (the lossless reference) and one through
``sim_vehicles proxy`` at each loss level (both directions, with 10 % reordering and 50 +- 25 ms
delay), all real processes on loopback, scored from the emulator's ground truth (``gcs evaluate``).
Prints a markdown table (g per run, g - lossless, exit status, setpoints expired, vehicles lost,
commands re-sent, wall time) and writes the rows as JSON.  Not part of ``make test``.

    .venv/bin/python bench/bench_faults.py [--seeds 1 2 3] [--loss 0 0.1 0.2 0.4] [--steps 6]
        [--speedup 5] [--alpha A] [--burst P:R ...] [--out results/bench_faults.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(
    0, str(ROOT / "tests" / "support")
)  # the fault tests' harness: the table flies what the tests fly

from faults_harness import Flown, fly, impairment_args
from serve_harness import DEMO


def resent(run: Flown) -> int:
    """Commands re-sent by the GCS (COMMAND_LONG with confirmation > 0 in its tlog)."""
    from pymavlink import mavutil

    from vehicles.mavlink.dialect import load

    load()
    conn = mavutil.mavlink_connection(str(run.log_dir / "mission.tlog"))
    n = 0
    while (m := conn.recv_match(type="COMMAND_LONG")) is not None:
        if m.get_srcSystem() == 255 and m.confirmation > 0:
            n += 1
    return n


def row(seed: int, link: str, run: Flown, reference: float | None) -> dict:
    scores = run.evaluate().get("steps", {}) if (run.log_dir / "truth.jsonl").exists() else {}
    end = (run.kind("end") or [{}])[-1].get("summary", {})
    g = scores.get("g")
    return {
        "seed": seed,
        "link": link,
        "code": run.code,
        "steps": len(run.kind("step")),
        "g": g,
        "dg": None if g is None or reference is None else g - reference,
        "setpoints_expired": end.get("setpoints_expired"),
        "lost": end.get("lost"),
        "resent": resent(run),
        "wall_s": round(run.wall_s, 1),
        "proxy": run.proxy_stats,
    }


def burst_loss(text: str) -> float:
    from sim_vehicles.netem.impairment import parse_burst

    return parse_burst(text).mean_loss


def table(rows: list[dict]) -> str:
    out = [
        "| seed | link | exit | steps | g | g - lossless | setpoints expired | lost | commands re-sent | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        g = "-" if r["g"] is None else f"{r['g']:.4f}"
        dg = "" if r["dg"] is None else f"{r['dg']:+.4f}"
        out.append(
            f"| {r['seed']} | {r['link']} | {r['code']} | {r['steps']} | {g} | {dg} | {r['setpoints_expired']} | "
            f"{r['lost']} | {r['resent']} | {r['wall_s']} |"
        )
    return "\n".join(out)


def summary(rows: list[dict]) -> str:
    out = [
        "| link | missions | exit 0 | mean g - lossless | max abs | setpoints expired |",
        "|---|---|---|---|---|---|",
    ]
    for link in dict.fromkeys(r["link"] for r in rows if r["link"] != "direct"):
        rs = [r for r in rows if r["link"] == link]
        dg = [r["dg"] for r in rs if r["dg"] is not None]
        mean = f"{sum(dg) / len(dg):+.4f}" if dg else "-"
        worst = f"{max(abs(x) for x in dg):.4f}" if dg else "-"
        out.append(
            f"| {link}, 10% reorder, 50+-25 ms | {len(rs)} | {sum(r['code'] == 0 for r in rs)} | "
            f"{mean} | {worst} | {sum(r['setpoints_expired'] or 0 for r in rs)} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.4])
    ap.add_argument(
        "--burst",
        nargs="*",
        default=[],
        metavar="P:R",
        help="also Gilbert-Elliott links (sim_vehicles proxy --burst P:R)",
    )
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--alpha", type=float, help="planner.alpha instead of the demo's 0.5")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench_faults.json")
    args = ap.parse_args(argv)
    rows: list[dict] = []
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="bench_faults-") as tmp:
        config = DEMO
        if args.alpha is not None:
            text, n = re.subn(r"^alpha = .*$", f"alpha = {args.alpha}", DEMO.read_text(), flags=re.MULTILINE)
            assert n == 1, f"no alpha line in {DEMO}"
            config = Path(tmp) / "demo-alpha.toml"
            config.write_text(text)
        for seed in args.seeds:
            base = fly(
                Path(tmp) / f"s{seed}-direct", seed, args.steps, None, speedup=args.speedup, config=config
            )
            rows.append(row(seed, "direct", base, None))
            reference = rows[-1]["g"]
            links = [(f"{loss:.0%} loss", impairment_args(loss)) for loss in args.loss]
            links += [
                (f"burst {b} ({burst_loss(b):.0%} loss)", ["--burst", b, *impairment_args(0.0)[2:]])
                for b in args.burst
            ]
            for i, (label, flags) in enumerate(links):
                run = fly(
                    Path(tmp) / f"s{seed}-{i}", seed, args.steps, flags, speedup=args.speedup, config=config
                )
                rows.append(row(seed, label, run, reference))
                r = rows[-1]
                print(
                    f"seed {seed} {label}: exit {r['code']} g {r['g']} dg {r['dg']}",
                    file=sys.stderr,
                    flush=True,
                )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} CPUs",
                "speedup": args.speedup,
                "steps": args.steps,
                "alpha": args.alpha,
                "rows": rows,
            },
            indent=2,
        )
    )
    print(table(rows))
    print()
    print(summary(rows))
    print(
        f"\n{len(rows)} missions in {time.monotonic() - t0:.0f} s (--speedup {args.speedup:g}, {args.steps} steps, "
        f"alpha {args.alpha if args.alpha is not None else 'of the demo'}; {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f} at the end)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
