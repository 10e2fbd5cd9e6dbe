"""Run a scenario into files: the capture a live service would have recorded, and the truth.

``simulate(scenario, out_dir, seed)`` writes into ``out_dir``:

- ``capture.jsonl``: DESIGN §7 capture (header with the FeedNavConfig the run used, then one
  record per chunk in time order: IMU frames, NMEA sentences, WXT messages, actuator JSON,
  and each total station's GeoCOM dialogue, tx requests and rx replies);
- ``truth_cabin.csv``, ``truth_stewart.csv``: ``t,x,y,z,yaw,pitch,roll`` of the c and s origins
  (m in F, deg) at ``truth.rate_hz``;
- ``plan_cabin.csv``, ``plan_stewart.csv``: the planned trajectories (no control errors, no
  cable modes): the paper's "astronomical observation trajectory" reference;
- ``source.csv``: ``t,az_deg,za_deg`` of the source at 1 Hz;
- ``scenario.json``: the scenario as run, with its phases.
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from api_schema.config import (
    ActuatorSensor,
    FeedNavConfig,
    GnssSensor,
    ImuSensor,
    TotalStationSensor,
    WeatherSensor,
)
from api_schema.defaults import default_config
from simulator import streams
from simulator.feed_support import FeedSupportTruth
from simulator.scenario import Scenario

Progress = Callable[[float, float], None]

_IMU_SPEC_KEYS = (
    "gyro_arw_deg_rt_h",
    "gyro_bias_instability_deg_h",
    "gyro_bias_repeatability_deg_h",
    "gyro_bias_corr_time_s",
    "gyro_scale_ppm",
    "accel_vrw_ug_rt_hz",
    "accel_bias_ug",
    "accel_bias_instability_ug",
    "accel_bias_corr_time_s",
    "accel_scale_ppm",
    "gyro_range_deg_s",
    "accel_range_g",
)


def scenario_config(
    scn: Scenario, base: FeedNavConfig | None = None, faults: bool = False
) -> FeedNavConfig:
    """The configuration a service needs for this scenario: the reference layout (or
    ``base``'s) with the scenario's sensor settings (rates, data-sheet errors, TS timing).
    The plant is always simulated from the true one; ``faults`` gives the one the service is
    told (the scenario's ``[faults]``), which the capture's header carries."""
    cfg = (base or default_config()).model_dump(mode="python")
    d = scn.data
    ts = d["ts"]
    ts_mode = str(ts["mode"])
    tracking = ts_mode == "tracking"
    fast = ts_mode in ("fast", "tracking")
    delay = 0.5 * sum(ts["fast_latency_s"]) if fast else float(ts["delay_s"])
    cycle = 1.0 / min(ts["fast_rate_hz"]) if fast else float(ts["cycle_s"])
    for s in cfg["sensors"]:
        kind = s["kind"]
        if kind == "imu":
            s["rate_hz"] = float(d["imu"]["rate_hz"])
            for k in _IMU_SPEC_KEYS:
                s["spec"][k] = float(d["imu"][k])
        elif kind == "gnss":
            s["rate_hz"] = float(d["gnss"]["rate_hz"])
            s["latency_s"] = float(d["gnss"]["latency_s"])
        elif kind == "total_station":
            s["instrument_delay_s"] = delay
            # uniform latency in fast mode: sigma = width / sqrt(12)
            lo_hi = ts["fast_latency_s"]
            s["time_sigma_s"] = (
                (float(lo_hi[1]) - float(lo_hi[0])) / 12**0.5
                if fast
                else max(float(ts["delay_jitter_s"]), 0.001)
            )
            if tracking:
                # as a tracking Leica is configured: TMC_GetFullMeas (DistTime), paced polls;
                # the distance's shortest age at its first reply is the data sheet's 195 ms,
                # what the envelope of DistTime leaves is a few ms
                s["timing"] = "tracking"
                s["measure_rpc"] = "full"
                s["poll_rate_hz"] = float(ts.get("poll_rate_hz", 10.0))
                s["instrument_delay_s"] = float(lo_hi[0])
                s["time_sigma_s"] = 0.005
            else:
                # the instrument answers when a measurement is done: angles and distance of
                # one instant, instrument_delay_s before the reply
                s["timing"] = "reply"
                s["measure_rpc"] = "simple"
                s["delay_sigma_s"] = max(3.0 * float(s["time_sigma_s"]), 0.01)
            # the driver waits for each reply (reply_timeout_s, default 2 s) and pauses
            # poll_interval_s after it: with a 2.4 s cycle, ask 1 s before the next result
            s["poll_interval_s"] = max(0.0, cycle - 1.0) if not fast else 0.0
            s["reply_timeout_s"] = max(float(s["reply_timeout_s"]), 1.5 + delay)
            s["ppm_mode"] = str(ts["ppm_mode"])
            s["angle_sigma_arcsec"] = float(ts["angle_sigma_arcsec"])
            s["distance_sigma_mm"] = float(ts["distance_sigma_mm"])
            s["distance_sigma_ppm"] = float(ts["distance_sigma_ppm"])
        elif kind == "weather":
            s["rate_hz"] = float(d["weather_sensor"]["rate_hz"])
        elif kind == "actuators":
            s["rate_hz"] = float(d["actuators"]["rate_hz"])
            s["ab_sigma_arcsec"] = float(d["actuators"]["ab_sigma_arcsec"])
            s["leg_sigma_mm"] = float(d["actuators"]["leg_sigma_mm"])
    cfg["geometry"]["cabin_max_inclination_deg"] = float(d["plan"]["cabin_max_inclination_deg"])
    if faults:
        _configure_faults(cfg, d.get("faults", {}))
    return FeedNavConfig.model_validate(cfg)


def _configure_faults(cfg: dict[str, Any], faults: dict[str, Any]) -> None:
    """The scenario's ``[faults]``: what the service is told wrong (the truth is right).

    ``ts_delay_error_s = {ts3 = 0.29}`` adds to a station's ``instrument_delay_s``;
    ``ts_position_error_m = {ts2 = [0.005, 0, 0]}`` to its ``station_F_m``;
    ``antenna_error_m = {gnss2 = [0.05, 0, 0]}`` to an antenna's ``antenna_c_m``;
    ``imu_mounting_error_deg = {imu_cabin = [0, 0.1, 0]}`` to an IMU's mounting yaw, pitch,
    roll. A name the configuration does not have is an error.
    """
    by_name = {s["name"]: s for s in cfg["sensors"]}
    table = (
        ("ts_delay_error_s", "instrument_delay_s", None),
        ("ts_position_error_m", "station_F_m", None),
        ("antenna_error_m", "antenna_c_m", None),
        ("imu_mounting_error_deg", "mounting", "rotation_deg"),
    )
    for key, fld, sub in table:
        for name, err in dict(faults.get(key, {})).items():
            if name not in by_name:
                raise ValueError(f"[faults] {key}: no sensor {name!r}")
            holder = by_name[name][fld] if sub is not None else by_name[name]
            f = sub if sub is not None else fld
            if isinstance(err, list):
                holder[f] = [float(a) + float(b) for a, b in zip(holder[f], err, strict=True)]
            else:
                holder[f] = float(holder[f]) + float(err)


def config_json(cfg: FeedNavConfig) -> dict[str, Any]:
    out: dict[str, Any] = cfg.model_dump(mode="json")
    out.get("rest", {}).pop("api_key", None)
    return out


def gnss_silence(scn: Scenario, name: str) -> list[tuple[float, float]]:
    g = scn.data["gnss"]
    iv = scn.rel(g.get("outage", []))
    if name in g.get("silent", []):
        iv.append((-math.inf, math.inf))
    return iv


def sensor_chunks(
    truth: FeedSupportTruth,
    cfg: FeedNavConfig,
    seed: int,
    ta: float,
    tb: float,
    errors: bool = True,
    with_ts: bool = True,
    progress: Callable[[str], None] | None = None,
    carry: dict[str, Any] | None = None,
) -> list[streams.Chunk]:
    """Every enabled sensor's chunks over [ta, tb); ``carry`` as ``streams.Window``'s, for
    windows that follow each other."""
    scn = truth.scn
    d = scn.data
    out: list[streams.Chunk] = []
    w = streams.Window(truth, seed, ta, tb, errors, carry)
    for s in cfg.sensors:
        if not s.enabled:
            continue
        if isinstance(s, ImuSensor):
            out.append(streams.imu_chunk(w, s, d["imu"]))
        elif isinstance(s, GnssSensor):
            out.append(streams.gnss_chunk(w, s, d["gnss"], gnss_silence(scn, s.name)))
        elif isinstance(s, WeatherSensor):
            out.append(streams.weather_chunk(w, s, d["weather_sensor"]))
        elif isinstance(s, ActuatorSensor):
            out.append(streams.actuator_chunk(w, s, d["actuators"]))
        elif isinstance(s, TotalStationSensor) and with_ts:
            out.append(streams.ts_dialogue(w, s, d["ts"]))
        else:
            continue
        if progress is not None:
            progress(s.name)
    return out


def write_capture(
    path: Path, cfg: FeedNavConfig, chunks: list[streams.Chunk], started: float
) -> int:
    """Merge the chunks by time into a capture file; return the number of records."""
    t = np.concatenate([np.asarray(c.t, dtype=float) for c in chunks] + [np.zeros(0)])
    idx = np.concatenate([np.full(len(c.t), i) for i, c in enumerate(chunks)] + [np.zeros(0)])
    pos = np.concatenate([np.arange(len(c.t)) for c in chunks] + [np.zeros(0)])
    order = np.lexsort((pos, idx, t))
    header = {
        "capture": 1,
        "started": datetime.fromtimestamp(started, UTC).isoformat().replace("+00:00", "Z"),
        "config": config_json(cfg),
    }
    heads = [f'"stream":{json.dumps(c.stream)},"dir":' for c in chunks]
    b64 = base64.b64encode
    with path.open("w", encoding="ascii") as f:
        f.write(json.dumps(header, separators=(",", ":")) + "\n")
        lines = []
        for k in order.tolist():
            c = chunks[int(idx[k])]
            j = int(pos[k])
            dr = "rx" if c.dirs is None else c.dirs[j]
            lines.append(
                f'{{"t":{c.t[j]:.6f},{heads[int(idx[k])]}"{dr}","data":"'
                f'{b64(c.data[j]).decode()}"}}\n'
            )
            if len(lines) >= 20000:
                f.write("".join(lines))
                lines.clear()
        f.write("".join(lines))
    return int(order.size)


def write_truth(truth: FeedSupportTruth, out: Path) -> None:
    rate = float(truth.scn.data["truth"]["rate_hz"])
    n = math.floor((truth.t_end - truth.t_begin) * rate) + 1
    t = truth.t_begin + np.arange(n) / rate
    bodies = (
        ("truth_cabin", truth.cabin),
        ("truth_stewart", truth.stewart),
        ("plan_cabin", truth.cabin_plan),
        ("plan_stewart", truth.stewart_plan),
    )
    for name, traj in bodies:
        pos, ypr = traj.pose(t)
        deg = np.degrees(ypr)
        deg[:, 0] = (deg[:, 0] + 180.0) % 360.0 - 180.0
        np.savetxt(
            out / f"{name}.csv",
            np.column_stack([t, pos, deg]),
            delimiter=",",
            fmt=["%.4f", "%.6f", "%.6f", "%.6f", "%.8f", "%.8f", "%.8f"],
            header="t,x,y,z,yaw,pitch,roll",
            comments="",
        )
    ts = np.arange(math.ceil(truth.t_begin), truth.t_end + 1e-9, 1.0)
    az, za = truth.source_az_za(ts)
    np.savetxt(
        out / "source.csv",
        np.column_stack([ts, np.degrees(az), np.degrees(za)]),
        delimiter=",",
        fmt=["%.3f", "%.6f", "%.6f"],
        header="t,az_deg,za_deg",
        comments="",
    )


@dataclass
class SimResult:
    out_dir: Path
    records: int
    t_begin: float
    t_end: float
    phases: list[dict[str, Any]]


def simulate(
    scenario: str | Scenario,
    out_dir: str | Path,
    seed: int = 0,
    errors: bool = True,
    progress: Progress | None = None,
    base_config: FeedNavConfig | None = None,
) -> SimResult:
    """Simulate a scenario into ``out_dir`` (see the module docstring)."""
    scn = scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = scenario_config(scn, base_config)
    total = float(len([s for s in cfg.sensors if s.enabled]) + 3)
    done = [0.0]

    def step(_: str = "") -> None:
        done[0] += 1.0
        if progress is not None:
            progress(done[0], total)

    truth = FeedSupportTruth(scn, cfg, seed)
    step("truth")
    chunks = sensor_chunks(truth, cfg, seed, truth.t_begin, truth.t_end, errors, True, step)
    told = scenario_config(scn, base_config, faults=True)  # what the service is told
    n = write_capture(out / "capture.jsonl", told, chunks, truth.t_begin)
    step("capture")
    write_truth(truth, out)
    phases = [{"name": p.name, "start": p.start, "end": p.end} for p in scn.phases()]
    meta = {
        "name": scn.name,
        "description": scn.data.get("description", ""),
        "seed": seed,
        "errors": errors,
        "t_begin": truth.t_begin,
        "t_start": scn.t_start,
        "t_end": truth.t_end,
        "phases": phases,
        "records": n,
        "scenario": scn.data,
    }
    (out / "scenario.json").write_text(json.dumps(meta, indent=1, default=str) + "\n")
    step("truth files")
    return SimResult(out, n, truth.t_begin, truth.t_end, phases)
