"""Cost of the navigation core: per IMU step, per update, and cabin replay speed.

Run: .venv/bin/python bench/bench_fusion.py [--duration 120] [--rate 200] [--repeat 3]

CPU time of this process (time.process_time), best of ``--repeat`` runs, so the figures
hold on a busy machine: one core. The scenario is the tests' compact truth
(tests/fusion/fusion_scenario.py): a cabin swaying on its cables, the seed paper's
Table 1 IMU, six antennas at 6.5 m radius with 6 / 8.5 mm noise (half white, half 60 s
Gauss-Markov) and 10-300 ms receiver latency.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fusion.measurements import AntennaPositions
from fusion.navigator import CabinNavigator
from fusion.types import GnssFix, ImuSample
from tests.fusion import fusion_scenario as fs

cpu = time.process_time


def per_call(fn: Callable[[], object], n: int, repeat: int = 3) -> float:
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = cpu()
        for _ in range(n):
            fn()
        best = min(best, (cpu() - t0) / n * 1e6)
    return best


def replay(sc: fs.Scenario, nav: CabinNavigator) -> tuple[float, float, float, int, int]:
    ti = tg = 0.0
    ni = ng = 0
    for _, ev in sc.events:
        if isinstance(ev, ImuSample):
            a = cpu()
            nav.feed_imu(ev)
            ti += cpu() - a
            ni += 1
        else:
            assert isinstance(ev, GnssFix)
            a = cpu()
            nav.feed_gnss(ev)
            tg += cpu() - a
            ng += 1
    return ti + tg, ti, tg, ni, ng


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = fs.make(args.duration, seed=1, rate_hz=args.rate)
    dur = float(sc.truth.t[-1] - sc.truth.t[0])
    print(f"cabin scenario: {dur:.0f} s, IMU {args.rate:g} Hz, 6 antennas at 20 Hz")
    models = ("gauss_markov", "white")
    navs: dict[str, CabinNavigator] = {}
    for every, rate in ((1, None), (4, None), (1, 50.0)):
        # best of --repeat runs, the two GNSS error models interleaved: the machine is
        # shared, the minimum is the code's own cost
        runs: dict[str, list[tuple[float, float, float, int, int]]] = {m: [] for m in models}
        for _ in range(args.repeat):
            for m in models:
                cfg = dataclasses.replace(
                    sc.cfg, output_every=every, output_rate_hz=rate, gnss_error_model=m
                )
                navs[m] = CabinNavigator(cfg)
                runs[m].append(replay(sc, navs[m]))
        what = (
            f"estimate every {every} IMU step{'s' if every > 1 else ''}"
            if rate is None
            else f"estimates on the {rate:g} Hz pose grid"
        )
        for m in models:
            total, ti, tg, ni, ng = min(runs[m])
            print(
                f"  replay ({what}, {m}): "
                f"{dur / total:6.1f}x real time  "
                f"[IMU {ti / ni * 1e6:5.1f} us/sample (incl. covariance and epochs due), "
                f"GNSS {tg / ng * 1e6:5.1f} us/fix (incl. batched updates)]"
            )
    for m in models:
        micro(navs[m], sc, args.rate, m)
    return 0


def micro(nav: CabinNavigator, sc: fs.Scenario, rate_hz: float, model: str) -> None:
    print(f"  -- {model}: {nav.filt.n_states if nav.filt else 0} states")
    f = nav.filt
    assert f is not None
    s = ImuSample(t=f.t, dt=1 / rate_hz, dtheta=(1e-6, -2e-6, 3e-7), dvel=(0.0, 0.0, 0.049))
    sd = f.sd
    us = per_call(lambda: sd.step(s.dtheta, s.dvel, s.dt), 20000)
    print(f"  strapdown step          {us:6.1f} us")

    def prop() -> None:
        f.propagate(dataclasses.replace(s, t=f.t + s.dt))

    print(f"  InsFilter.propagate     {per_call(prop, 20000):6.1f} us (amortised covariance)")

    def flush() -> None:
        f._acc_dt = 0.05
        f.flush()

    n = f.n_states
    print(f"  covariance propagation  {per_call(flush, 2000):6.1f} us ({n}x{n}, one interval)")
    st = f.state()
    fixes = {n: (st.lat, st.lon, st.h, np.array([0.006, 0.006, 0.0085])) for n in sc.cfg.antennas_c}
    levers = nav._levers_i
    gate = dataclasses.replace(f.cfg, gate_probability=1.0 - 1e-15)
    f.cfg = gate
    P = f.P.copy()

    x = f.aug_x
    gm = {n: (15 + 3 * i, x[3 * i : 3 * i + 3]) for i, n in enumerate(sc.cfg.antennas_c)}

    def upd() -> None:
        f.P = P.copy()
        f.history._c.clear()  # the bench repeats one epoch: keep the correction list short
        f.update(
            f.t - 0.1,
            AntennaPositions(fixes, levers, gm=gm if f.n_aug else None, n_states=f.n_states),
        )

    print(
        f"  update, 6 antennas      {per_call(upd, 2000):6.1f} us (18 rows, per-antenna gates,"
        " 100 ms late)"
    )
    print(f"  navigator output        {per_call(nav._output, 20000):6.1f} us (NavEstimate in F)")


if __name__ == "__main__":
    raise SystemExit(main())
