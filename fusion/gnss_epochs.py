"""GNSS intake: quality policy and sigmas per fix, and the antennas of one UTC epoch batched.

A fix is refused when it is not finite, when its quality fails the policy (RTK fixed = 4 is
used when ``min_quality <= 4``; RTK float = 5 is refused, down-weighted to ``float_sigma_m``
or accepted; other qualities need ``min_quality``), when it is tagged after its receive time
by more than the horizon (a host clock step), or when it is older than the latency horizon.
Its sigma is the receiver's GST sigma (floored at ``min_sigma_m``) or ``default_sigma_enu_m``.
An epoch is due when every antenna that reported within ``gnss_timeout_s`` has delivered it,
or at the latest ``latency_horizon_s`` after its time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fusion.types import GnssFix

# lat, lon (rad), h (m), sigma E, N, U (m), velocity E, N (m/s) or None
Fix = tuple[float, float, float, tuple[float, float, float], "tuple[float, float] | None"]


@dataclass(frozen=True, slots=True)
class GnssPolicy:
    float_policy: str = "downweight"  # refuse | downweight | accept
    float_sigma_m: float = 0.10
    min_quality: int = 4
    min_sigma_m: float = 0.001
    default_sigma_enu_m: tuple[float, float, float] = (0.006, 0.006, 0.0085)
    use_velocity: bool = True
    latency_horizon_s: float = 0.4
    gnss_timeout_s: float = 1.0
    # a fix that is not RTK fixed errs by an offset held for its whole episode, not by white
    # noise: its sigma is multiplied by this so that averaging many of them in a filter does
    # not make them count more than a few independent ones (sqrt(2 tau rate) for errors
    # correlated over tau)
    nonfixed_sigma_scale: float = 1.0


def fix_sigma(f: GnssFix, p: GnssPolicy) -> tuple[float, float, float] | None:
    """The 1-sigma (E, N, U) a fix is used with, or None when its quality is refused."""
    q = f.quality
    se = f.sigma_enu_m
    if se is not None and math.isfinite(se[0] + se[1] + se[2]) and min(se) > 0:
        lo = p.min_sigma_m
        sig = (max(se[0], lo), max(se[1], lo), max(se[2], lo))
    else:
        sig = p.default_sigma_enu_m
    if q == 5:
        if p.float_policy == "refuse":
            return None
        if p.float_policy == "downweight":
            fs = p.float_sigma_m
            sig = (max(sig[0], fs), max(sig[1], fs), max(sig[2], fs))
    elif q == 4:
        return sig if p.min_quality <= 4 else None
    elif q <= 0 or q < p.min_quality or q > 5:
        return None
    k = p.nonfixed_sigma_scale
    return sig if k == 1.0 else (sig[0] * k, sig[1] * k, sig[2] * k)


class EpochQueue:
    """Fixes waiting for the rest of their epoch; ``due(now)`` hands over complete ones."""

    def __init__(self, policy: GnssPolicy) -> None:
        self.policy = policy
        self.pending: dict[float, dict[str, Fix]] = {}
        self.next_check = math.inf
        self.last_fix_t: dict[str, float] = {}

    def add(self, f: GnssFix, t_now: float | None) -> str | None:
        """Queue a fix; returns why it was refused ("quality", "too_old") or None."""
        p = self.policy
        if not math.isfinite(f.t + f.lat_deg + f.lon_deg + f.h_m) or abs(f.lat_deg) > 90:
            return "quality"
        sig = fix_sigma(f, p)
        if sig is None:
            return "quality"
        if f.t_rx > 0.0 and f.t > f.t_rx + p.latency_horizon_s:
            # tagged after it was received: the receiver's clock and the host's disagree (a
            # host clock step); applied at its tag it would be applied at the wrong time
            return "quality"
        if t_now is not None and f.t < t_now - p.latency_horizon_s:
            return "too_old"
        vel = f.vel_en_mps if p.use_velocity else None
        if vel is not None and not math.isfinite(vel[0] + vel[1]):
            vel = None
        ep = self.pending.setdefault(round(f.t, 3), {})
        ep[f.antenna] = (math.radians(f.lat_deg), math.radians(f.lon_deg), f.h_m, sig, vel)
        if f.t > self.last_fix_t.get(f.antenna, -math.inf):
            self.last_fix_t[f.antenna] = f.t
        self._schedule()
        return None

    def n_active(self, t: float) -> int:
        """Antennas that reported within the GNSS timeout before ``t``."""
        lim = t - self.policy.gnss_timeout_s
        n = 0
        for v in self.last_fix_t.values():
            if v >= lim:
                n += 1
        return n

    def _schedule(self) -> None:
        nxt = math.inf
        if self.pending:
            h = self.policy.latency_horizon_s
            n_act = self.n_active(max(self.pending))
            for t, ep in self.pending.items():
                due = t if len(ep) >= n_act else t + h
                nxt = min(nxt, due)
        self.next_check = nxt

    def due(self, t_now: float) -> list[tuple[float, dict[str, Fix]]]:
        """Epochs ready at ``t_now``, oldest first, removed from the queue."""
        h = self.policy.latency_horizon_s
        out = []
        for t in sorted(self.pending):
            ep = self.pending[t]
            complete = len(ep) >= self.n_active(t)
            if t_now >= (t if complete else t + h):
                del self.pending[t]
                out.append((t, ep))
        self._schedule()
        return out

    def latest_position(self) -> tuple[float, float, float] | None:
        """Some antenna's position from the newest queued epoch (rad, rad, m)."""
        for t in sorted(self.pending, reverse=True):
            for v in self.pending[t].values():
                return v[0], v[1], v[2]
        return None
