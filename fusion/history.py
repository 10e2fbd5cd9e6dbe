"""Nominal-state history for delayed measurements (GNSS and total-station latency 10-300 ms).

The filter keeps running at the newest IMU time. A measurement of time t_m < now is applied
at its own time: its prediction uses the nominal state at t_m, rebuilt from this history and
corrected for every closed-loop correction applied after t_m (attitude rotation, velocity
change, position change, and the position a velocity correction implies over the interval);
its Jacobian is transported to the current error state with H (I - F (now - t_m)). Process
noise over the latency (a few hundred ms of a navigation-grade IMU) is neglected.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from itertools import islice

from fusion import earth
from fusion.rotation import quat_rotate_small_t

# (t, lat, lon, h, ve, vn, vu, qw, qx, qy, qz)
Entry = tuple[float, float, float, float, float, float, float, float, float, float, float]
# (t, dphi_e, dphi_n, dphi_u, dve, dvn, dvu, dlat, dlon, dh)  -- amounts *subtracted* / rotated
CorrEntry = tuple[float, float, float, float, float, float, float, float, float, float]


class NominalHistory:
    """A ring of nominal states at IMU times and of the corrections applied since."""

    def __init__(self, horizon_s: float) -> None:
        self.horizon_s = horizon_s
        self._t: deque[float] = deque()
        self._e: deque[Entry] = deque()
        self._c: deque[CorrEntry] = deque()
        self._ct: deque[float] = deque()  # the corrections' times
        self._sorted = True  # ... non-decreasing, as the filter's time is

    def clear(self) -> None:
        self._t.clear()
        self._e.clear()
        self._c.clear()
        self._ct.clear()
        self._sorted = True

    @property
    def oldest(self) -> float | None:
        return self._t[0] if self._t else None

    def push(self, e: Entry) -> None:
        self._t.append(e[0])
        self._e.append(e)
        limit = e[0] - self.horizon_s
        t = self._t
        while len(t) > 2 and t[1] < limit:
            t.popleft()
            self._e.popleft()
        c, ct = self._c, self._ct
        while ct and ct[0] < limit:
            c.popleft()
            ct.popleft()

    def push_correction(self, c: CorrEntry) -> None:
        if self._ct and c[0] < self._ct[-1]:
            self._sorted = False  # (the filter's time does not go back; if it did: scan all)
        self._c.append(c)
        self._ct.append(c[0])

    def lookup(self, t: float) -> Entry | None:
        """Nominal state at ``t`` as it would be after all later corrections (None: not held)."""
        ts = self._t
        if not ts or t < ts[0] - 1e-9 or t > ts[-1] + 1e-9:
            return None
        i = bisect.bisect_left(ts, t)
        if i == 0:
            e = self._e[0]
        elif i >= len(ts):
            e = self._e[-1]
        else:
            a, b = self._e[i - 1], self._e[i]
            w = (t - a[0]) / (b[0] - a[0]) if b[0] > a[0] else 1.0
            e = _interp(a, b, w)
        return self._apply_later_corrections(e, t)

    def _apply_later_corrections(self, e: Entry, t: float) -> Entry:
        _, lat, lon, h, ve, vn, vu, qw, qx, qy, qz = e
        px = py = pz = 0.0
        dve = dvn = dvu = 0.0
        dpe = dpn = 0.0
        dlat = dlon = dh = 0.0
        # the corrections after t, oldest first (the same sums, in the same order, as a
        # scan of them all that skips the earlier ones)
        first = bisect.bisect_right(self._ct, t) if self._sorted else 0
        for c in islice(self._c, first, None):
            tc = c[0]
            if tc <= t:
                continue
            px += c[1]
            py += c[2]
            pz += c[3]
            dve += c[4]
            dvn += c[5]
            dvu += c[6]
            dlat += c[7]
            dlon += c[8]
            dh += c[9]
            # a velocity correction at tc also corrects the displacement over (t, tc)
            dpe += c[4] * (tc - t)
            dpn += c[5] * (tc - t)
            dh -= c[6] * (tc - t)
        if px == py == pz == dve == dvn == dvu == dlat == dlon == dh == 0.0:
            return e
        rm, rn = earth.radii(lat)
        lat2 = lat - dlat + dpn / (rm + h)
        lon2 = lon - dlon + dpe / ((rn + h) * math.cos(lat))
        h2 = h - dh
        qw, qx, qy, qz = quat_rotate_small_t((px, py, pz), (qw, qx, qy, qz))
        return (t, lat2, lon2, h2, ve - dve, vn - dvn, vu - dvu, qw, qx, qy, qz)


def _interp(a: Entry, b: Entry, w: float) -> Entry:
    u = 1.0 - w
    qw, qx, qy, qz = (u * a[7 + k] + w * b[7 + k] for k in range(4))
    inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return (
        u * a[0] + w * b[0],
        u * a[1] + w * b[1],
        u * a[2] + w * b[2],
        u * a[3] + w * b[3],
        u * a[4] + w * b[4],
        u * a[5] + w * b[5],
        u * a[6] + w * b[6],
        qw * inv,
        qx * inv,
        qy * inv,
        qz * inv,
    )
