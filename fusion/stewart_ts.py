"""The Stewart navigator's total stations: screening, atmosphere, measurement, polar start.

Each observation (Hz, V, slope distance on one prism) is screened (a known station, a usable
GeoCOM return code, finite and physical values), its distance corrected for the atmosphere of
the latest accepted weather sample (``fusion.atmosphere``: the TM30 ppm, at most
``weather_max_age_s`` old; without one the ppm's uncertainty goes into the measurement) and
made a ``TsObservationModel`` through the prism's lever arm. Before the filter starts, the
observations wait as polar fixes of their prisms: three or more prisms place and orient the
platform when no cabin pose is there to start it.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from fusion.atmosphere import (
    WeatherScreen,
    corrected_distance,
    ppm_tm30,
    standard_pressure_hpa,
)
from fusion.earth import FastFrame, ecef_to_geodetic
from fusion.stewart_config import StewartNavigatorConfig
from fusion.ts_measurements import (
    Station,
    TsObservationModel,
    make_station,
    pose_from_points,
    position_from_observation,
)
from fusion.types import SourceCounters, TsObservation, WeatherSample

Array = NDArray[np.float64]

GOOD_RC = 0
REDUCED_RC = (1283, 1284)  # GeoCOM: measured with reduced accuracy


class TsAiding:
    """The total stations of one navigator and the air their lines of sight cross."""

    def __init__(self, cfg: StewartNavigatorConfig, frame: FastFrame) -> None:
        self.cfg = cfg
        self.frame = frame
        self.stations: dict[str, Station] = {
            s.name: make_station(
                frame,
                s.name,
                s.pos_F,
                s.hz_zero_azimuth_deg,
                s.prism,
                s.angle_sigma_arcsec,
                s.distance_sigma_mm,
                s.distance_sigma_ppm,
                s.time_sigma_s,
            )
            for s in cfg.stations
        }
        self.ppm: float | None = None
        self.t_weather: float | None = None
        # the air the lines of sight cross: about the stations' mean height
        site_h = float(ecef_to_geodetic(np.asarray(cfg.origin_ecef, dtype=float))[2])
        if cfg.stations:
            site_h += float(np.mean([st.pos_F[2] for st in cfg.stations]))
        self.weather_screen = WeatherScreen(standard_pressure_hpa(site_h))
        self.init_fixes: dict[str, deque[tuple[float, Array]]] = {}

    def feed_weather(self, w: WeatherSample, c: SourceCounters) -> None:
        """Take a weather sample (counted in ``c``) unless the screen refuses it."""
        if self.weather_screen.check(w.t, w.temp_c, w.pressure_hpa, w.humidity_pct):
            c.refused_quality += 1
            return
        self.ppm = ppm_tm30(w.temp_c, w.pressure_hpa, min(100.0, max(0.0, w.humidity_pct)))
        self.t_weather = w.t
        c.used += 1
        c.last_t = w.t

    def ppm_at(self, t: float) -> float | None:
        """The atmospheric ppm at ``t`` (None: no weather recent enough)."""
        if self.ppm is None or self.t_weather is None:
            return None
        if abs(t - self.t_weather) > self.cfg.weather_max_age_s:
            return None
        return self.ppm

    def screen(
        self, o: TsObservation, counters: dict[str, SourceCounters]
    ) -> tuple[Station, SourceCounters] | None:
        """The station of a usable observation and its counters; None (counted as refused,
        a new counter for an unknown station) otherwise."""
        c = counters.get(o.station)
        st = self.stations.get(o.station)
        if c is None or st is None:
            counters.setdefault(o.station, SourceCounters()).refused_quality += 1
            return None
        if o.rc != GOOD_RC and o.rc not in REDUCED_RC:
            c.refused_quality += 1
            return None
        if not all(math.isfinite(v) for v in (o.t, o.hz_rad, o.v_rad, o.slope_m, o.ppm_set)) or (
            o.slope_m <= 0.0 or not 0.0 < o.v_rad < math.pi
        ):
            c.refused_quality += 1
            return None
        return st, c

    def model(
        self,
        o: TsObservation,
        st: Station,
        lever_i: Array,
        use_angles: bool = True,
        use_range: bool = True,
        sigma_time_s: float | None = None,
    ) -> TsObservationModel:
        """The measurement of a screened observation of ``st`` on a prism at ``lever_i``
        (its angles, its distance or both; timed to ``sigma_time_s``, None: the station's)."""
        scale = self.cfg.reduced_accuracy_scale if o.rc in REDUCED_RC else 1.0
        ppm_sigma = 0.0
        ppm = self.ppm_at(o.t)
        if ppm is None:
            ppm_sigma = self.cfg.no_weather_ppm_sigma
        return TsObservationModel(
            frame=self.frame,
            station=st,
            lever_i=lever_i,
            hz_rad=o.hz_rad,
            v_rad=o.v_rad,
            slope_reported_m=o.slope_m,
            ppm_set=o.ppm_set,
            ppm_atm=ppm,
            ppm_sigma=ppm_sigma,
            sigma_scale=scale,
            use_angles=use_angles and self.cfg.use_ts_angles,
            use_range=use_range,
            name=st.name,
            sigma_time_s=sigma_time_s,
        )

    def keep_for_init(self, st: Station, o: TsObservation) -> None:
        """Before the start, polar fixes of the prisms wait for a TS-only initialisation."""
        ppm = self.ppm_at(o.t)
        d = corrected_distance(o.slope_m, o.ppm_set, 0.0 if ppm is None else ppm)
        fixes = self.init_fixes.setdefault(st.prism, deque(maxlen=8))
        fixes.append((o.t, position_from_observation(st, o.hz_rad, o.v_rad, d)))

    def init_pose(self, t: float) -> tuple[Array, Array] | None:
        """(pos_F, mat_Fs) of the platform at ``t`` from its prisms' polar fixes of the last
        ``ts_init_window_s`` (None: fewer than three prisms, or on a line)."""
        window = self.cfg.ts_init_window_s
        prisms_s = self.cfg.prisms_s
        body, world = [], []
        for name, fixes in self.init_fixes.items():
            recent = [p for tf, p in fixes if t - window <= tf <= t + 0.05]
            if recent and name in prisms_s:
                body.append(np.asarray(prisms_s[name], dtype=float))
                world.append(np.mean(recent, axis=0))
        if len(body) < 3:
            return None
        return pose_from_points(np.array(body), np.array(world))
