"""A total station as the GeoCOM driver meets it: measurement clock, errors, replies.

The instrument measures on its own clock: in ``paper`` mode one measurement every
``cycle_s`` (seed Table 3: 2.4 s, 10 ms delay), in ``fast`` mode 5-7 measurements a second,
each reported 195-295 ms after it was taken, with a 0.8 s gap about once a minute (FAST field
tests). In both a measurement request is answered when the next measurement not yet delivered
is ready (each measurement reported once, angles and distance of one instant). In
``tracking`` mode the instrument behaves as GeoCOM documents a tracking Leica: its EDM
measures at 5-7 Hz, each distance ready 195-295 ms after it was taken; every
TMC_GetSimpleMea / TMC_GetFullMeas is answered at once with angles measured at the call
(``angle_delay_s`` earlier, 0 by default) and the newest finished distance, the same one
again until the next is ready, 2167 with its DistTime on the instrument's own clock (a
counter in ms with an offset in ``clock_offset_s`` and a drift in ``clock_drift_ppm``).
``angles_with_distance = true`` makes it an instrument that answers every poll with its
newest complete measurement (angles taken with the distance, repeated until the next), and
``full_meas = false`` one without TMC_GetFullMeas (RC 5): no DistTime.

Replies carry the prism's Hz (clockwise from the instrument's zero direction), V (zenith
angle) and slope distance at their measurement times: angle noise 0.5", distance
0.5 mm + 1 ppm, and the atmosphere: the reported distance is
``D (1 + ppm_set 1e-6) / (1 + dD1 1e-6)`` with dD1 the true atmospheric correction. While the
line of sight is lost (fog) the reply is RC 1292 and AUT_LockIn fails with 8710.

The same object serves the capture writer (driven by the driver's own policy, ``streams``)
and the live TCP server (``live``): ``handle(request, t)`` returns the reply and when to send it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adapters.geocom import GeoComRequest, encode_reply

Array = NDArray[np.float64]
ARCSEC = math.pi / (180.0 * 3600.0)

RC_OK = 0
RC_NO_DISTANCE = 1292  # TMC_DIST_ERROR
RC_NO_TARGET = 8710  # AUT_RC_NO_TARGET
RC_NOT_IMPLEMENTED = 5  # GRC_NOT_IMPL


class MeasurementClock:
    """Measurement instants and the instant each result is ready, generated lazily."""

    def __init__(
        self, rng: np.random.Generator, p: dict[str, Any], t0: float, errors: bool = True
    ) -> None:
        self.rng, self.p, self.errors = rng, p, errors
        self.fast = str(p["mode"]) in ("fast", "tracking")
        self.t_next = t0 + (rng.uniform(0.0, 1.0) * self._interval() if errors else 0.0)
        self.next_gap = t0 + self._gap_wait()

    def _interval(self) -> float:
        if self.fast:
            lo, hi = self.p["fast_rate_hz"]
            return 1.0 / float(self.rng.uniform(lo, hi)) if self.errors else 2.0 / (lo + hi)
        return float(self.p["cycle_s"])

    def _latency(self) -> float:
        if self.fast:
            lo, hi = self.p["fast_latency_s"]
            return float(self.rng.uniform(lo, hi)) if self.errors else 0.5 * (lo + hi)
        j = float(self.p["delay_jitter_s"])
        d = float(self.p["delay_s"])
        return d + (float(self.rng.uniform(-j, j)) if self.errors and j > 0 else 0.0)

    def _gap_wait(self) -> float:
        every = float(self.p["fast_gap_every_s"])
        if not self.fast or every <= 0:
            return math.inf
        return float(self.rng.uniform(0.5, 1.5)) * every

    def next(self) -> tuple[float, float]:
        """(measurement time, ready time) of the next measurement."""
        t_m = self.t_next
        self.t_next = t_m + self._interval()
        if self.t_next >= self.next_gap:
            self.t_next += float(self.p["fast_gap_s"])
            self.next_gap = self.t_next + self._gap_wait()
        return t_m, t_m + self._latency()


@dataclass
class StationGeometry:
    pos_F: Array
    mat_Ft: Array  # levelled instrument frame t -> F (z on the ellipsoid normal, y at Hz=0)


def hz_v_slope(geom: StationGeometry, prism_F: Array) -> tuple[Array, Array, Array]:
    """Hz (rad, [0, 2 pi)), V (zenith angle) and slope distance to prism points (N, 3)."""
    d = (np.atleast_2d(prism_F) - geom.pos_F) @ geom.mat_Ft  # rows: vec_t
    hz = np.mod(np.arctan2(d[:, 0], d[:, 1]), 2.0 * math.pi)
    v = np.arctan2(np.hypot(d[:, 0], d[:, 1]), d[:, 2])
    return hz, v, np.linalg.norm(d, axis=1)


class Instrument:
    """One total station answering GeoCOM requests."""

    def __init__(
        self,
        name: str,
        geom: StationGeometry,
        prism_at: Callable[[float], Array],
        atm_ppm_at: Callable[[float], float],
        lost: Callable[[float], bool],
        p: dict[str, Any],
        rng: np.random.Generator,
        t0: float,
        crc: bool = False,
        errors: bool = True,
    ) -> None:
        self.name, self.geom, self.prism_at, self.atm_ppm_at = name, geom, prism_at, atm_ppm_at
        self.lost, self.p, self.rng, self.crc, self.errors = lost, p, rng, crc, errors
        self.clock = MeasurementClock(rng, p, t0, errors)
        self.pending = self.clock.next()
        self.ppm_set = 0.0
        self.locked = False
        self.turn = 0.004  # instrument's own reply time to a simple command, s
        self.tracking = str(p["mode"]) == "tracking"
        self.t0 = t0
        self.clock_offset_s = 0.0
        self.clock_drift = 0.0
        if self.tracking:
            # its own clock: a counter in ms since power-on, with an offset and a drift
            lo, hi = p.get("clock_offset_s", [0.0, 1000.0])
            dlo, dhi = p.get("clock_drift_ppm", [-50.0, 50.0])
            self.clock_offset_s = float(rng.uniform(lo, hi)) if errors else 0.5 * (lo + hi)
            self.clock_drift = (float(rng.uniform(dlo, dhi)) if errors else 0.0) * 1e-6
            self.edm: list[tuple[float, float, float]] = []  # (t_meas, t_ready, distance)
            self._edm_next = self.clock.next()
            self.angle_delay_s = float(p.get("angle_delay_s", 0.0))
            self._angles_of: dict[float, tuple[float, float]] = {}

    def dist_time_ms(self, t: float) -> int:
        """The instrument clock's reading (ms since power-on) at host time ``t``."""
        return round(1e3 * (self.clock_offset_s + (t - self.t0) * (1.0 + self.clock_drift)))

    def _edm_newest(self, t: float) -> tuple[float, float, float] | None:
        """The newest distance the EDM has finished by ``t`` (None: none yet)."""
        while self._edm_next[0] <= t:
            t_m, t_r = self._edm_next
            self.edm.append((t_m, t_r, self.distance(t_m)))
            self._edm_next = self.clock.next()
        ready = [e for e in self.edm if e[1] <= t]
        if not ready:
            return None
        newest = max(ready, key=lambda e: e[0])
        self.edm = [e for e in self.edm if e[0] >= newest[0]]
        return newest

    def distance(self, t_m: float) -> float:
        """Reported slope distance of a measurement taken at ``t_m``, with its error."""
        _, _, d = hz_v_slope(self.geom, self.prism_at(t_m))
        d_rep = float(d[0]) * (1.0 + self.ppm_set * 1e-6) / (1.0 + self.atm_ppm_at(t_m) * 1e-6)
        if self.errors:
            s_d = (
                float(self.p["distance_sigma_mm"]) * 1e-3
                + float(self.p["distance_sigma_ppm"]) * 1e-6 * d_rep
            )
            d_rep += float(self.rng.normal(0.0, s_d))
        return d_rep

    def angles(self, t: float) -> tuple[float, float]:
        """Hz, V measured at ``t``, with the angle noise."""
        hz, v, _ = hz_v_slope(self.geom, self.prism_at(t))
        hz0, v0 = float(hz[0]), float(v[0])
        if self.errors:
            s_a = float(self.p["angle_sigma_arcsec"]) * ARCSEC
            hz0 = (hz0 + float(self.rng.normal(0.0, s_a))) % (2.0 * math.pi)
            v0 += float(self.rng.normal(0.0, s_a))
        return hz0, v0

    def _tracking_reply(
        self,
        rpc: int,
        t: float,
        reply: Callable[..., tuple[float, bytes, dict[str, Any]]],
        info: dict[str, Any],
    ) -> tuple[float, bytes, dict[str, Any]]:
        """GeoCOM as documented for tracking: angles at the call, the newest distance."""
        wait = 0.0
        newest = self._edm_newest(t)
        if newest is None:  # nothing finished yet: wait for the first (the call's WaitTime)
            first = min(e[1] for e in self.edm) if self.edm else self._edm_next[1]
            wait = max(0.0, first - t)
            newest = self._edm_newest(t + wait)
        if rpc == 2167 and not self.p.get("full_meas", True):
            return reply(t + self.turn, RC_NOT_IMPLEMENTED)
        t_a = t + wait - self.angle_delay_s
        if self.p.get("angles_with_distance", False) and newest is not None:
            # an instrument that answers with its newest complete measurement: the angles
            # were taken with that distance (the same reply again until the next)
            t_a = newest[0]
            if newest[0] not in self._angles_of:
                self._angles_of = {newest[0]: self.angles(t_a)}
            hz, v = self._angles_of[newest[0]]
        else:
            hz, v = self.angles(t_a)
        t_r = t + wait + self.turn
        if self.lost(t_a) or not self.locked or newest is None:
            self.locked = False
            return reply(t_r, RC_NO_DISTANCE, _no_distance(rpc, hz, v))
        t_m, _, d = newest
        info.update(ok=True, t_meas=t_a, t_dist=t_m)
        if rpc == 2108:
            return reply(t_r, RC_OK, (hz, v, d))
        return reply(t_r, RC_OK, (hz, v, 0.5 * ARCSEC, 0.0, 0.0, 0.0, d, self.dist_time_ms(t_m)))

    def _take_after(self, t: float) -> tuple[float, float]:
        while self.pending[1] <= t:
            self.pending = self.clock.next()
        m = self.pending
        self.pending = self.clock.next()
        return m

    def measure(self, t_m: float) -> tuple[float, float, float]:
        """Hz, V, reported slope distance at ``t_m`` with the instrument's errors."""
        hz, v, d = hz_v_slope(self.geom, self.prism_at(t_m))
        d_rep = float(d[0]) * (1.0 + self.ppm_set * 1e-6) / (1.0 + self.atm_ppm_at(t_m) * 1e-6)
        hz0, v0 = float(hz[0]), float(v[0])
        if self.errors:
            s_a = float(self.p["angle_sigma_arcsec"]) * ARCSEC
            s_d = (
                float(self.p["distance_sigma_mm"]) * 1e-3
                + float(self.p["distance_sigma_ppm"]) * 1e-6 * d_rep
            )
            hz0 = (hz0 + float(self.rng.normal(0.0, s_a))) % (2.0 * math.pi)
            v0 += float(self.rng.normal(0.0, s_a))
            d_rep += float(self.rng.normal(0.0, s_d))
        return hz0, v0, d_rep

    def handle(self, req: GeoComRequest, t: float) -> tuple[float, bytes, dict[str, Any]]:
        """(reply time, reply bytes, what happened) for a request received at ``t``."""
        rpc, trid = req.rpc, req.trid
        info: dict[str, Any] = {"rpc": rpc}

        def reply(
            t_r: float, rc: int, values: tuple[object, ...] = ()
        ) -> tuple[float, bytes, dict[str, Any]]:
            info["rc"] = rc
            return t_r, encode_reply(rc, values, trid, crc=self.crc), info

        if rpc in (0, 17021, 17008, 18007, 9027):
            return reply(t + self.turn, RC_OK)
        if rpc == 2148:  # TMC_SetAtmPpm
            if req.params:
                try:
                    self.ppm_set = float(str(req.params[0]))
                except (TypeError, ValueError):
                    return reply(t + self.turn, 2)  # GRC_IVPARAM
            return reply(t + self.turn, RC_OK)
        if rpc == 2151:
            return reply(t + self.turn, RC_OK, (self.ppm_set,))
        if rpc == 9013:  # AUT_LockIn: search and lock on the prism
            if self.lost(t):
                self.locked = False
                return reply(t + 1.0, RC_NO_TARGET)
            self.locked = True
            return reply(t + 0.3, RC_OK)
        if rpc == 2008:
            return reply(t + self.turn, RC_OK)
        if rpc == 6021:  # MOT_ReadLockStatus
            return reply(t + self.turn, RC_OK, (1 if self.locked and not self.lost(t) else 0,))
        if rpc in (2108, 2167) and self.tracking:
            return self._tracking_reply(rpc, t, reply, info)
        if rpc in (2108, 2167):
            t_m, t_ready = self._take_after(t)
            t_ready = max(t_ready, t + self.turn)
            info["t_meas"] = t_m
            hz, v, d = self.measure(t_m)
            if self.lost(t_m) or not self.locked:
                self.locked = False
                return reply(t_ready, RC_NO_DISTANCE, _no_distance(rpc, hz, v))
            info["ok"] = True
            if rpc == 2108:
                return reply(t_ready, RC_OK, (hz, v, d))
            return reply(
                t_ready, RC_OK, (hz, v, 0.5 * ARCSEC, 0.0, 0.0, 0.0, d, self.dist_time_ms(t_m))
            )
        return reply(t + self.turn, RC_NOT_IMPLEMENTED)


def _no_distance(rpc: int, hz: float, v: float) -> tuple[object, ...]:
    """The values of a reply without a distance: the call's layout, the distance 0 (GeoCOM
    fills what it could not measure with zeros; geocompy decodes 2167 only with all eight)."""
    if rpc == 2167:
        return (hz, v, 0.5 * ARCSEC, 0.0, 0.0, 0.0, 0.0, 0)
    return (hz, v, 0.0)
