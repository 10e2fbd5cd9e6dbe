"""Initial alignment of an IMU recording: the attitude at --end from the data in [--start, --end].

FILE is a PSINS text SIMU log (the format of data/psins-lasergyro; position from its header)
or a FeedNav capture (DESIGN §7; the IMU stream is decoded with the KVH decoder, the position
is the site origin of the capture's config unless --lat/--lon/--h say otherwise; times are
seconds from the first IMU sample, or absolute UTC when above 1e8). Coarse alignment by
gravity in the inertial frame (or the double-vector method of the seed paper's eqs. 1-2 with
--coarse double_vector), then a zero-velocity Kalman filter over the window on a still or
swaying base. Attitude of the IMU sensor frame in local ENU, 3-1-2 yaw/pitch/roll (DESIGN §2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from adapters.psins import is_psins_text, read_psins
from fusion import earth
from fusion.alignment import AlignmentResult, FineAlignConfig, align
from fusion.error_model import ImuErrorSpec
from service.progress import Progress

_ABS = 1e8


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="PSINS text IMU log or FeedNav capture")
    p.add_argument("--start", type=float, required=True, help="window start, s")
    p.add_argument("--end", type=float, required=True, help="window end (attitude time), s")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--sensor", help="capture: IMU stream name (default: the cabin IMU)")
    p.add_argument("--lat", type=float, help="latitude, deg (overrides the file)")
    p.add_argument("--lon", type=float, help="longitude, deg")
    p.add_argument("--h", type=float, help="ellipsoidal height, m")
    p.add_argument(
        "--coarse",
        choices=("inertial", "double_vector"),
        default="inertial",
        help="coarse method: gravity in the inertial frame (a swaying base), or the paper's "
        "double vector on the first --coarse-s (a still base only: on the rocking laser-gyro "
        "base its yaw is off by up to 24 deg, too far for the linear fine filter)",
    )
    p.add_argument("--coarse-s", type=float, default=60.0, help="double_vector window, s")
    p.add_argument("--gyro-arw", type=float, default=0.005, help="deg/sqrt(h)")
    p.add_argument("--gyro-bias", type=float, default=0.02, help="turn-on gyro bias 1-sigma, deg/h")
    p.add_argument("--accel-vrw", type=float, default=20.0, help="ug/sqrt(Hz)")
    p.add_argument("--accel-bias", type=float, default=100.0, help="accelerometer bias, ug")
    p.add_argument("--zupt-sigma", type=float, default=0.01, help="base sway velocity, m/s")
    p.add_argument("--position-sigma", type=float, default=0.05, help="base sway, m")


def _load_capture(
    path: str, sensor: str | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float]]:
    from adapters.kvh import KvhDecoder
    from service.capture import CaptureReader

    rd = CaptureReader.open(path)
    cfg: dict[str, Any] = rd.config
    imus = [s for s in cfg.get("sensors", []) if isinstance(s, dict) and s.get("kind") == "imu"]
    if sensor is None:
        pick = next((s for s in imus if s.get("body") == "cabin"), imus[0] if imus else None)
    else:
        pick = next((s for s in imus if s.get("name") == sensor), None)
    if pick is None:
        raise ValueError(f"{path}: no IMU stream {sensor or ''} in the capture's config")
    name = str(pick["name"])
    dec = KvhDecoder(float(pick.get("rate_hz", 200.0)), name)
    t: list[float] = []
    th: list[tuple[float, float, float]] = []
    dv: list[tuple[float, float, float]] = []
    for rec in rd.records():
        if rec.stream != name or rec.dir != "rx":
            continue
        for s in dec.feed(rec.data, rec.t):
            if s.valid:
                t.append(s.t)
                th.append(s.dtheta)
                dv.append(s.dvel)
    site = cfg.get("site", {}) if isinstance(cfg.get("site"), dict) else {}
    origin = site.get("origin_ecef_m", earth.FAST_ORIGIN_ECEF)
    lat, lon, h = earth.ecef_to_geodetic(np.asarray(origin, dtype=float))
    return np.array(t), np.array(th).reshape(-1, 3), np.array(dv).reshape(-1, 3), (lat, lon, h)


def run_align(args: argparse.Namespace) -> tuple[AlignmentResult, float]:
    """Load FILE and align; returns the result and the time offset of the file's clock."""
    path = str(args.file)
    if is_psins_text(path):
        rec = read_psins(path)
        t, th, dv = rec.t, rec.dtheta, rec.dvel
        pos = (math.radians(rec.lat_deg), math.radians(rec.lon_deg), rec.h_m)
        offset = 0.0
    else:
        t, th, dv, pos = _load_capture(path, args.sensor)
        if len(t) == 0:
            raise ValueError(f"{path}: no IMU samples")
        offset = 0.0 if args.start > _ABS else float(t[0])
    lat = math.radians(args.lat) if args.lat is not None else pos[0]
    lon = math.radians(args.lon) if args.lon is not None else pos[1]
    h = args.h if args.h is not None else pos[2]
    spec = ImuErrorSpec.from_turn_on_biases(
        args.gyro_arw, args.gyro_bias, args.accel_vrw, args.accel_bias
    )
    cfg = FineAlignConfig(
        spec=spec,
        coarse=args.coarse,
        coarse_s=args.coarse_s,
        zupt_sigma=args.zupt_sigma,
        position_sigma_m=args.position_sigma,
    )
    with Progress("align", unit="samples") as bar:
        res = align(t, th, dv, lat, lon, h, args.start + offset, args.end + offset, cfg, bar)
    return res, offset


def result_json(res: AlignmentResult, t_end: float) -> dict[str, Any]:
    y, p, r = (math.degrees(v) for v in res.ypr)
    sy, sp, sr = (math.degrees(v) for v in res.sigma_ypr)
    return {
        "t": t_end,
        "yaw_deg": y,
        "pitch_deg": p,
        "roll_deg": r,
        "sigma_deg": {"yaw": sy, "pitch": sp, "roll": sr},
    }


def main(args: argparse.Namespace) -> int:
    if not Path(args.file).is_file():
        print(f"feednav align: {args.file}: no such file", file=sys.stderr)
        return 2
    if args.end <= args.start:
        print("feednav align: --end must be after --start", file=sys.stderr)
        return 2
    try:
        res, _ = run_align(args)
    except ValueError as err:
        print(f"feednav align: {err}", file=sys.stderr)
        return 2
    out = result_json(res, args.end)
    if args.json:
        print(json.dumps(out))
    else:
        s = out["sigma_deg"]
        print(f"attitude at t = {args.end:g} s (IMU sensor frame in local ENU, 3-1-2):")
        print(f"  yaw   {out['yaw_deg']:10.4f} deg  +- {s['yaw']:.4f}")
        print(f"  pitch {out['pitch_deg']:10.4f} deg  +- {s['pitch']:.4f}")
        print(f"  roll  {out['roll_deg']:10.4f} deg  +- {s['roll']:.4f}")
        gb = np.degrees(res.gyro_bias) * 3600.0
        print(f"  gyro bias estimate {gb[0]:+.4f} {gb[1]:+.4f} {gb[2]:+.4f} deg/h")
    return 0
