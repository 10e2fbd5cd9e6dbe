"""IMU gaps in the navigators (``fusion.navigator``; the Stewart's uses ``held_rates`` too).

Two kinds. A few frames lost before a sample, that the decoder did not bridge (``gap`` > 0
and not ``bridged``): ``held_rates`` assumes the rates held over them, rather than lose the
motion (time would advance without the travel). No IMU for longer than ``max_gap_s`` (a link
down, a gateway restarted), when the strapdown integrated nothing: ``carry_over`` moves the
position on with the velocity and widens the covariance by what the cabin may have done
unseen, so that the antennas take it back at once.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fusion import earth
from fusion.cabin_config import CabinNavigatorConfig
from fusion.ins_filter import InsFilter
from fusion.stewart_imu import floor_position
from fusion.types import ImuSample


def refusal(s: ImuSample, t_last: float | None) -> str | None:
    """Why a navigator whose newest IMU sample is at ``t_last`` cannot use ``s``: "invalid"
    (flagged so, or a non-finite field), "too_old" (not after ``t_last``), or None."""
    a, v = s.dtheta, s.dvel
    if not s.valid or not math.isfinite(a[0] + a[1] + a[2] + v[0] + v[1] + v[2] + s.t + s.dt):
        return "invalid"
    if t_last is not None and s.t <= t_last:
        return "too_old"
    return None


def held_rates(s: ImuSample) -> ImuSample:
    """``s`` over itself and the ``s.gap`` frames lost before it, at its own rates."""
    k = 1 + s.gap
    a, v = s.dtheta, s.dvel
    return dataclasses.replace(
        s,
        dt=k * s.dt,
        dtheta=(a[0] * k, a[1] * k, a[2] * k),
        dvel=(v[0] * k, v[1] * k, v[2] * k),
    )


def carry_over(f: InsFilter, cfg: CabinNavigatorConfig, gap_s: float, t_resume: float) -> None:
    """The filter ``f`` carried over ``gap_s`` without IMU to ``t_resume``: position moved
    with the velocity, covariance widened by ``gap_speed_mps``, ``gap_accel_mps2`` and
    ``gap_rate_deg_s`` over the gap, the nominal history started again there."""
    sd = f.sd
    rm, rn = earth.radii(sd.lat)
    sd.lat += sd.vn * gap_s / (rm + sd.h)
    sd.lon += sd.ve * gap_s / ((rn + sd.h) * math.cos(sd.lat))
    sd.h += sd.vu * gap_s
    dp = cfg.gap_speed_mps * gap_s
    dv = cfg.gap_accel_mps2 * gap_s
    da = math.radians(cfg.gap_rate_deg_s) * gap_s
    floor_position(f, np.full(3, dp * dp), dv * dv, da * da)
    # the state is at the resumption now: no fix of the gap can be applied at its time
    # (they are refused as too old), the history starts again here
    sd.t = t_resume
    f.restart_history()
