"""Live latency: from an IMU datagram's send to its pose's Zenoh publication, at a subscriber.

Run: .venv/bin/python bench/bench_latency.py [--seconds 30] [--rates 200,1000]

Three processes on one host (one clock): ``feednav run`` (the service), this process (the
static plant of tests/faults/plant.py streaming every sensor of the reference layout at its
rate over loopback UDP/TCP, recording the send time of every IMU frame), and a Zenoh
subscriber in a child process of its own that records the receive time of every pose.

Each published pose carries ``t``, its IMU sample's time: the frame counter at the nominal
rate anchored to receive times, a smooth clock. A pose's latency is its age at the
subscriber (receive time - ``t``) plus the median offset of those frame times against the
plant's send times (``t`` - send time of the nearest frame: the mean receive delay the
anchor follows). Its uncertainty is the plant's own send jitter on a loaded machine
(``anchor_spread_p99_ms``: how far single frames left the smooth schedule). Beside it,
each pose's latency from its own frame's send (``from_send_*``): the frame is found by its
place on the plant's periodic schedule (t - due of one frame is a constant whatever the
jitter of either side; ``match_spread_p99_ms`` says how far it strays), so the plant's own
send jitter is not in that figure. p50,
p99 and max per body, once with the IMUs at 200 Hz, then (a new service) at 1000 Hz, after
alignment, for ``--seconds`` each. The load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


FLOOR_KEY = "bench/latency/floor"
FLOOR_HZ = 50.0


def subscriber(endpoint: str, out: str, seconds: float, floor_endpoint: str | None) -> int:
    """Child process: record (rx time, body, t, seq, mode) of every pose, and (rx time, send
    time) of every datagram the floor's relay put."""
    import zenoh

    from tests.service.netutil import zenoh_client_config

    rows: list[tuple[float, str, float, int, str]] = []
    floor: list[tuple[float, float]] = []

    def cb(sample: Any) -> None:
        rx = time.time()
        d = json.loads(bytes(sample.payload.to_bytes()))
        rows.append((rx, d["body"], d["t"], d["seq"], d["mode"]))

    def cb_floor(sample: Any) -> None:
        rx = time.time()
        floor.append((rx, float(bytes(sample.payload.to_bytes()))))

    s = zenoh.open(zenoh_client_config(endpoint))
    sub = s.declare_subscriber("fast/feed/*/pose", cb)
    fs = zenoh.open(zenoh_client_config(floor_endpoint)) if floor_endpoint else None
    fsub = fs.declare_subscriber(FLOOR_KEY, cb_floor) if fs is not None else None
    print("ready", flush=True)
    time.sleep(seconds)
    sub.undeclare()
    s.close()
    if fs is not None and fsub is not None:
        fsub.undeclare()
        fs.close()
    Path(out).write_text(json.dumps({"poses": rows, "floor": floor}))
    return 0


def relay(udp_port: int, endpoint: str) -> int:
    """Child process, the floor: each UDP datagram put at once on Zenoh, as the service puts
    a pose (asyncio datagram protocol, a peer session configured by the service's own
    ``zenoh_config``, express, drop on congestion), with
    nothing in between. Its latency under the same load is what this host and its scheduler
    cost; the service's figures are read against it. Runs until stdin closes."""
    import asyncio

    import zenoh

    from api_schema.config import ZenohOutput
    from service.zenoh_session import zenoh_config

    s = zenoh.open(zenoh_config(ZenohOutput(mode="peer", listen=[endpoint])))
    pub = s.declare_publisher(
        FLOOR_KEY, congestion_control=zenoh.CongestionControl.DROP, express=True
    )

    class Relay(asyncio.DatagramProtocol):
        def datagram_received(self, data: bytes, addr: Any) -> None:
            pub.put(data)

    async def main() -> None:
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(Relay, local_addr=("127.0.0.1", udp_port))
        print("ready", flush=True)
        await loop.run_in_executor(None, sys.stdin.read)

    asyncio.run(main())
    s.close()
    return 0


def floor_sender(port: int, stop: Any) -> None:
    """Thread of the plant's process: a datagram with its send time to the relay at
    ``FLOOR_HZ``, while the plant streams."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    period = 1.0 / FLOOR_HZ
    due = time.monotonic()
    while not stop.is_set():
        due += period
        time.sleep(max(0.0, due - time.monotonic()))
        sock.sendto(repr(time.time()).encode(), ("127.0.0.1", port))
    sock.close()


def measure(rate: float, seconds: float, work: Path) -> dict[str, Any]:
    import threading

    from tests.faults.harness import ServiceProcess, fault_config, wait_for
    from tests.faults.plant import Plant
    from tests.service.netutil import free_port

    def sensors(ss: list[dict[str, Any]]) -> list[dict[str, Any]]:
        for s in ss:
            if s["kind"] == "imu":
                s["rate_hz"] = rate
        return ss

    work.mkdir(parents=True, exist_ok=True)
    cfg = fault_config(work, sensors=sensors, capture={"enabled": False})
    out = work / "poses.json"
    with ServiceProcess(cfg, work) as svc:
        plant = Plant(cfg, seed=5)
        plant.imu_log = {}
        with plant:
            wait_for(
                lambda: svc.mode("cabin") == "gnss_ins" and svc.mode("stewart") == "ts_ins",
                60.0,
                0.25,
                "aligned",
            )
            udp_port = free_port(socket.SOCK_DGRAM)
            floor_ep = f"tcp/127.0.0.1:{free_port()}"
            rel = subprocess.Popen(
                [sys.executable, __file__, "--relay", str(udp_port), "--endpoint", floor_ep],
                cwd=ROOT,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            assert rel.stdout is not None and rel.stdin is not None
            rel.stdout.readline()
            stop = threading.Event()
            sender = threading.Thread(target=floor_sender, args=(udp_port, stop), daemon=True)
            sub = subprocess.Popen(
                [
                    sys.executable,
                    __file__,
                    "--subscribe",
                    cfg.output.listen[0],
                    "--endpoint",
                    floor_ep,
                    "--out",
                    str(out),
                    "--seconds",
                    str(seconds),
                ],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                text=True,
            )
            assert sub.stdout is not None
            sub.stdout.readline()
            sender.start()
            sub.wait(seconds + 30)
            stop.set()
            sender.join()
            rel.stdin.close()
            rel.wait(10)
            h = svc.health()
    got = json.loads(out.read_text())
    rows = got["poses"]
    floor = np.asarray(got["floor"], dtype=float).reshape(-1, 2)
    body_imu = {"cabin": "imu_cabin", "stewart": "imu_stewart"}
    res: dict[str, Any] = {"imu_rate_hz": rate, "seconds": seconds}
    for body, imu in body_imu.items():
        log = np.asarray(plant.imu_log[imu])
        due, tx = log[:, 0], log[:, 1]
        ps = [r for r in rows if r[1] == body and r[4] != "invalid"]
        t = np.array([r[2] for r in ps])
        rx = np.array([r[0] for r in ps])
        # the pose's age at the subscriber (rx - t) plus the median offset of the service's
        # frame times against the plant's send times (t - send of the nearest frame): the
        # delay from a frame's send to its pose's arrival, up to the plant's own send jitter
        i = np.clip(np.searchsorted(tx, t), 1, len(tx) - 1)
        k = np.where(np.abs(tx[i] - t) < np.abs(tx[i - 1] - t), i, i - 1)
        anchor = t - tx[k]
        off = float(np.median(anchor))
        resid = anchor - off
        age = rx - t
        lat = (age + off) * 1e3
        # each pose's own frame: t is the frame counter on a smooth clock and the plant's
        # schedule ``due`` is periodic, so t - due of the same frame is a constant (up to the
        # anchor's slow drift) whatever either side's jitter; the pose's latency from its
        # frame's actual send is then rx - tx of that frame, without the plant's send jitter
        off_d = float(np.median(t - due[k]))
        j = np.clip(np.searchsorted(due, t - off_d), 1, len(due) - 1)
        m = np.where(np.abs(due[j] - (t - off_d)) < np.abs(due[j - 1] - (t - off_d)), j, j - 1)
        lat_f = (rx - tx[m]) * 1e3
        res[body] = {
            "poses": len(lat),
            "p50_ms": float(np.percentile(lat, 50)),
            "p99_ms": float(np.percentile(lat, 99)),
            "max_ms": float(lat.max()),
            "from_send_p50_ms": float(np.percentile(lat_f, 50)),
            "from_send_p99_ms": float(np.percentile(lat_f, 99)),
            "from_send_max_ms": float(lat_f.max()),
            # how far t - due strays from its constant: the matching needs << half a period
            "match_spread_p99_ms": float(np.percentile(np.abs(t - due[m] - off_d), 99) * 1e3),
            "clock_offset_ms": off * 1e3,
            "age_p50_ms": float(np.percentile(age, 50) * 1e3),
            "age_p99_ms": float(np.percentile(age, 99) * 1e3),
            "anchor_spread_p99_ms": float(np.percentile(np.abs(resid), 99) * 1e3),
            "send_jitter_p99_ms": float(np.percentile(np.abs(tx - due), 99) * 1e3),
        }
    fl = (floor[:, 0] - floor[:, 1]) * 1e3
    res["floor"] = {
        "datagrams": len(fl),
        "expected": int(seconds * FLOOR_HZ),  # in the subscriber's window at FLOOR_HZ
        "p50_ms": float(np.percentile(fl, 50)) if len(fl) else None,
        "p99_ms": float(np.percentile(fl, 99)) if len(fl) else None,
        "max_ms": float(fl.max()) if len(fl) else None,
    }
    res["service"] = {
        "longest_step_ms": h["fusion"]["longest_step_s"] * 1e3,
        "longest_step_cpu_ms": h["fusion"]["longest_step_cpu_s"] * 1e3,
        "steps": h["fusion"]["steps"],
        "steps_over_2ms": h["fusion"]["steps_over_2ms"],
        "slowest_sample": h["fusion"]["slowest_sample"],
        "slowest_samples": h["fusion"]["slowest_samples"],
        "gc": h["fusion"]["gc"],
        "fusion_dropped": h["fusion"]["dropped"],
        "loop_lag": h["fusion"].get("loop_lag"),
        "imu_over_rate": {
            s["name"]: s["bad_frames"].get("over_rate", 0)
            for s in h["sensors"]
            if s["kind"] == "imu"
        },
    }
    res["loadavg"] = os.getloadavg()
    res["t_end"] = time.time()
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rates", default="200,1000")
    ap.add_argument("--subscribe", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--relay", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.subscribe:
        return subscriber(args.subscribe, args.out, args.seconds, args.endpoint)
    if args.relay:
        return relay(args.relay, args.endpoint)
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-latency-") as tmp:
        for rate in (float(r) for r in args.rates.split(",")):
            r = measure(rate, args.seconds, Path(tmp) / f"r{rate:g}")
            results.append(r)
            for body in ("cabin", "stewart"):
                b = r[body]
                print(
                    f"IMU {rate:g} Hz, {body:8s}: p50 {b['p50_ms']:.2f} ms, "
                    f"p99 {b['p99_ms']:.2f} ms,"
                    f" max {b['max_ms']:.1f} ms over {b['poses']} poses "
                    f"(anchor spread p99 {b['anchor_spread_p99_ms']:.2f} ms); from each "
                    f"frame's send: p50 {b['from_send_p50_ms']:.2f} ms, p99 "
                    f"{b['from_send_p99_ms']:.2f} ms, max {b['from_send_max_ms']:.1f} ms "
                    f"(match spread p99 {b['match_spread_p99_ms']:.3f} ms)",
                    flush=True,
                )
            f = r["floor"]
            if f["datagrams"]:
                print(
                    f"  floor (a UDP->Zenoh relay doing nothing else, same host, same load): "
                    f"p50 {f['p50_ms']:.2f} ms, p99 {f['p99_ms']:.2f} ms, max "
                    f"{f['max_ms']:.1f} ms over {f['datagrams']} datagrams "
                    f"({f['expected']} expected)",
                    flush=True,
                )
            sv = r["service"]
            gc2 = sv["gc"]["gen2"]
            print(
                f"  service: longest fusion step {sv['longest_step_ms']:.1f} ms wall, "
                f"{sv['longest_step_cpu_ms']:.1f} ms CPU; {sv['steps_over_2ms']} of "
                f"{sv['steps']} steps over 2 ms; slowest sample "
                f"{sv['slowest_sample']['kind']} {1e3 * sv['slowest_sample']['s']:.1f} ms; "
                f"gen-2 GC longest {1e3 * gc2['longest_s']:.1f} ms ({gc2['collections']}x); "
                "slowest samples (CPU ms, kind, s before the end) "
                + ", ".join(
                    f"{1e3 * x['cpu_s']:.1f} {x['kind']} {r['t_end'] - x['t']:.0f}"
                    for x in sv["slowest_samples"][:3]
                )
                + "; "
                f"load average {r['loadavg'][0]:.1f}",
                flush=True,
            )
    print(json.dumps({"bench": "latency", "results": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
