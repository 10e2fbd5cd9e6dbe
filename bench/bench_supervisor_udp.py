"""A 1000 Hz KVH stream over loopback UDP through SensorSupervisor: CPU per frame, losses.

Run: .venv/bin/python bench/bench_supervisor_udp.py [rate_hz] [seconds]
The sender is a separate process, so the figures are the receiver's alone.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time

from adapters.kvh import KvhDecoder
from adapters.supervisor import SensorSupervisor

SENDER = r"""
import socket, sys, time
from adapters.kvh import encode_frame
port, rate, secs = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0 = time.perf_counter()
for i in range(int(rate * secs)):
    s.sendto(encode_frame((1e-6, 0.0, 0.0), (0.0, 0.0, 9.8 / rate), i), ("127.0.0.1", port))
    d = t0 + (i + 1) / rate - time.perf_counter()
    if d > 0:
        time.sleep(d)
"""


async def main(rate: float, secs: float) -> None:
    n = 0

    def on_samples(batch: list[object]) -> None:
        nonlocal n
        n += len(batch)

    sup = SensorSupervisor(
        "imu", "udp://127.0.0.1:0", KvhDecoder(rate, "imu"), on_samples, None, rate
    )
    await sup.start()
    await asyncio.wait_for(sup.connected_event.wait(), 5)
    port = sup.snapshot().detail["local_address"][1]
    cpu0 = time.process_time()
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-c",
        SENDER,
        str(port),
        str(rate),
        str(secs),
        stdout=subprocess.DEVNULL,
    )
    await proc.wait()
    await asyncio.sleep(0.2)
    cpu = time.process_time() - cpu0
    snap = sup.snapshot()
    await sup.close()
    sent = int(rate * secs)
    print(
        f"{rate:.0f} Hz for {secs:.0f} s: received {n}/{sent} frames, "
        f"gaps {snap.flagged.get('gap', 0)}, bad {snap.bad_frames}, "
        f"receiver CPU {cpu / max(n, 1) * 1e6:.1f} us/frame ({cpu / secs * 100:.1f} % of a core)"
    )


if __name__ == "__main__":
    rate = float(sys.argv[1]) if len(sys.argv) > 1 else 1000.0
    secs = float(sys.argv[2]) if len(sys.argv) > 2 else 5.0
    asyncio.run(main(rate, secs))
