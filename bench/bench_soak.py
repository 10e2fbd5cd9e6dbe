"""Soak of ``feednav demo``: CPU share, resident memory over time, frames lost on loopback.

Run: .venv/bin/python bench/bench_soak.py [--seconds 3600] [--sample 5]

``feednav demo --no-simulator`` runs in a child process; the simulator's ``run_live`` (the
paper scenario, every sensor of the reference layout at its rate) streams from this process
and counts every frame it sends (tests/faults/soak.py). Every ``--sample`` seconds the
service's CPU time and resident set are read from /proc. Reported: the CPU share of one core
(service CPU seconds / wall seconds), RSS at start and end, the memory slope (least squares
over the run after its first third, MB per hour), and per sensor the frames sent against the
frames the service counted (decoded + refused): lost = sent - counted.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.faults.soak import run_soak  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3600.0)
    ap.add_argument("--sample", type=float, default=5.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-soak-") as tmp:
        r = run_soak(args.seconds, Path(tmp), sample_s=args.sample)
    rss = r.rss_mb
    print(f"demo for {r.duration_s:.0f} s: service CPU {100 * r.cpu_share:.1f} % of one core")
    print(
        f"RSS {rss[0][1]:.1f} MB at start, {rss[-1][1]:.1f} MB at the end; slope after the "
        f"first third {r.rss_slope_mb_per_h:+.1f} MB/h (growth {r.rss_growth_mb:+.2f} MB)"
    )
    total_sent = sum(r.sent.values())
    total_lost = sum(r.lost.values())
    print(f"frames sent {total_sent}, lost {total_lost}; refused {r.bad_frames}")
    print(f"modes at the end {r.modes}; fusion drops {r.fusion.get('dropped')}")
    print(f"load average {os.getloadavg()}")
    print(json.dumps({"bench": "soak", **r.as_dict()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
