"""The total stations' common timing error, seen against the kinematic chain.

A dating error that every station shares (a delay configured wrong on all of them, an
instrument type that reports older measurements than the driver assumes) is invisible among
the stations: together they describe the platform a little earlier or later on its own path,
and the filter follows. The kinematic chain (the cabin's GNSS/SINS pose, the A-B encoders and
the legs) places the platform independently of them. While the total stations aid, the
filter then sits at p(t - e) where the chain says p(t) + c (c: the chain's slow offset), so

    d = chain - filter = c + v e,      v the platform's velocity,

and e is the slope of d on v over a window in which the velocity changed (a source change:
0 to 0.4 m/s). The fit (c per axis, one e; weights from the chain's variance, widened by
``CORR`` for its slowly varying error) counts once it is significant (``|e|`` above ``MIN_S``
and ``N_SIGMA`` of its own sigma): it is then a problem to name, and the published sigma
carries it along the velocity (``v e``: a 0.3 s error is 0.12 m at 0.4 m/s, past the sigma
limit, so the pose turns ``invalid`` while the platform moves fast, and is good again, with
its sigma, while it tracks). It is not applied to the measurements: correcting every station
at once by a fitted lag moved the filter against its own measurements faster than it could
follow (tried on ``fault-ts-newest``); the per-station calibration and the configuration
(``instrument_delay_s``, ``timing``) are where a timing is put right.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


WINDOW = 240  # the chain poses fitted (4 min at the chain's 1 Hz)
MIN_SPEED_SPREAD = 0.05  # m/s: the velocity's spread over the window before e is fitted
N_SIGMA = 4.0  # e is significant past this many of its sigma ...
MIN_S = 0.03  # ... and past this many seconds
CORR = 10.0  # the chain's variance this many times over (its error is slow, not white)


class CommonTiming:
    """The stations' common timing offset from the chain (see the module): ``e_fit`` and
    ``sigma_fit`` (s) once the velocity has changed, ``detected`` once significant."""

    def __init__(self) -> None:
        self.e_fit: float | None = None
        self.sigma_fit: float | None = None
        self.detected = False
        self._y: deque[tuple[float, float, float]] = deque(maxlen=WINDOW)
        self._v: deque[tuple[float, float, float]] = deque(maxlen=WINDOW)
        self._w: deque[float] = deque(maxlen=WINDOW)

    def add(self, d_F: Array, v_F: Array, var: float) -> None:
        """One chain pose: ``d_F`` chain - filter (m), ``v_F`` the velocity (m/s), ``var``
        the chain position's variance per axis (m^2)."""
        if not (np.all(np.isfinite(d_F)) and np.all(np.isfinite(v_F)) and var > 0.0):
            return
        y = d_F
        self._y.append((float(y[0]), float(y[1]), float(y[2])))
        self._v.append((float(v_F[0]), float(v_F[1]), float(v_F[2])))
        self._w.append(1.0 / (var * CORR))
        if len(self._y) >= 20:
            self._fit()

    def _fit(self) -> None:
        y = np.array(self._y)
        v = np.array(self._v)
        w = np.array(self._w)[:, None]
        sw = float(np.sum(w[:, 0]))
        vc = v - (w * v).sum(axis=0) / sw  # the offsets c eliminated
        yc = y - (w * y).sum(axis=0) / sw
        svv = float(np.sum(w * vc * vc))
        spread = math.sqrt(svv / sw) if sw > 0 else 0.0
        if spread < MIN_SPEED_SPREAD:
            return  # the velocity has not changed enough to tell
        self.e_fit = float(np.sum(w * vc * yc)) / svv
        self.sigma_fit = 1.0 / math.sqrt(svv)
        self.detected = abs(self.e_fit) > max(MIN_S, N_SIGMA * self.sigma_fit)

    @property
    def sigma(self) -> float:
        """What the common timing leaves in the measurements' dating, s: the offset found
        and its sigma once significant, else 0 (left to the stations' own sigmas)."""
        if not self.detected or self.e_fit is None or self.sigma_fit is None:
            return 0.0
        return math.hypot(self.e_fit, self.sigma_fit)
