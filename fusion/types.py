"""The vocabulary shared by adapters, fusion and service: samples in, estimates out."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class Mode(StrEnum):
    """What a published pose rests on (DESIGN §6)."""

    ALIGNING = "aligning"
    GNSS_INS = "gnss_ins"
    TS_INS = "ts_ins"
    KINEMATIC = "kinematic"
    INS_ONLY = "ins_only"
    INVALID = "invalid"


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU increment, in the IMU's sensor frame.

    ``t`` is the end of the interval, UTC POSIX s, already smoothed against the frame
    sequence counter; ``dt`` the interval length; ``gap`` the frames missing before it (not
    bridged); ``bridged`` marks a sample the decoder made for a frame lost on the wire, its
    increments interpolated between its neighbours'.
    """

    t: float
    dt: float
    dtheta: Vec3
    dvel: Vec3
    seq: int = 0
    valid: bool = True
    gap: int = 0
    sensor: str = "imu"
    bridged: bool = False


@dataclass(frozen=True, slots=True)
class GnssFix:
    """One antenna's epoch, assembled from GGA (+ GST, RMC/VTG) of the same UTC time.

    ``h_m`` is the ellipsoidal height (GGA altitude + geoid separation). ``sigma_enu_m`` is
    the receiver's own 1-sigma (GST: lon, lat, alt) when it sent one. ``vel_en_mps`` is the
    horizontal velocity from RMC/VTG (east, north) when present. ``t_rx`` is the host
    receive time of the epoch's last sentence.
    """

    t: float
    antenna: str
    lat_deg: float
    lon_deg: float
    h_m: float
    quality: int
    sigma_enu_m: Vec3 | None = None
    vel_en_mps: tuple[float, float] | None = None
    n_sats: int = 0
    t_rx: float = 0.0


@dataclass(frozen=True, slots=True)
class TsObservation:
    """One total-station measurement as the instrument reported it.

    Angles in radians (``hz_rad`` clockwise from the instrument's zero direction, ``v_rad``
    the zenith angle), ``slope_m`` from the instrument centre to the prism, as reported
    (already multiplied by (1 + ppm_set 1e-6) by the instrument). ``t`` is the time of
    measurement (reply time less the driver's latency estimate and the instrument delay).
    ``rc`` is the GeoCOM return code of the reply (0, or 1283/1284 for reduced accuracy).

    A tracking instrument measures the angles at the call and reports the newest distance its
    EDM finished: ``t`` is then the time of the angles and ``t_dist`` that of the distance
    (None: the same as ``t``), each known to ``time_sigma_s`` / ``dist_time_sigma_s`` (None:
    the station's configured ``time_sigma_s``). ``angles_fresh`` / ``dist_fresh`` are False
    when the reply repeats the previous reply's angles / distance (the instrument had nothing
    newer): such a part is no new measurement and must not be used again. ``dist_timed``: the
    instrument dated the distance itself (TMC_GetFullMeas DistTime, on its own clock).
    ``angles_at_call``: the angles were measured at the call, as GeoCOM documents a tracking
    instrument (not with the distance), so that what is left of their dating is small.
    ``age_unknown``: a tracking station's instrument found to repeat whole measurements
    (angles with the distance) without dating them: how old they are when polled is only the
    configured ``instrument_delay_s`` (the kinematic chain alone can check it, once the
    platform's velocity changes).
    """

    t: float
    station: str
    hz_rad: float
    v_rad: float
    slope_m: float
    ppm_set: float = 0.0
    rc: int = 0
    t_rx: float = 0.0
    t_dist: float | None = None
    time_sigma_s: float | None = None
    dist_time_sigma_s: float | None = None
    angles_fresh: bool = True
    dist_fresh: bool = True
    dist_timed: bool = False
    angles_at_call: bool = False
    age_unknown: bool = False


@dataclass(frozen=True, slots=True)
class WeatherSample:
    """Air temperature (deg C), pressure (hPa), relative humidity (%)."""

    t: float
    temp_c: float
    pressure_hpa: float
    humidity_pct: float
    station: str = "weather"


@dataclass(frozen=True, slots=True)
class ActuatorSample:
    """A-B rotator angles (rad) and the six Stewart leg lengths (m)."""

    t: float
    ab_rad: tuple[float, float]
    legs_m: tuple[float, float, float, float, float, float]


@dataclass(frozen=True, slots=True)
class NavEstimate:
    """A body's pose at time ``t`` in F (the thing the service publishes).

    ``quat_FB`` is (w, x, y, z) of mat_FB (B the pose's body, c or s); ``ypr_deg`` the 3-1-2
    yaw, pitch, roll of DESIGN §2; ``sigma_pos_m`` and ``sigma_att_deg`` 1-sigma per axis
    (x, y, z) and (yaw, pitch, roll); ``sources`` the aiding sensors used within the last
    aiding window; ``aiding_age_s`` the age of the newest accepted aiding measurement (None: never).
    """

    t: float
    body: str
    pos_F: Vec3
    vel_F: Vec3
    quat_FB: Quat
    ypr_deg: Vec3
    sigma_pos_m: Vec3
    sigma_att_deg: Vec3
    mode: Mode
    sources: tuple[str, ...] = ()
    aiding_age_s: float | None = None


@dataclass(slots=True)
class SourceCounters:
    """What a navigator did with one aiding source's measurements."""

    used: int = 0
    rejected_gate: int = 0
    refused_quality: int = 0
    too_old: int = 0
    last_t: float | None = None


@dataclass(slots=True)
class NavStatus:
    """A navigator's own account of itself, for /health."""

    body: str
    mode: Mode = Mode.INVALID
    mode_since: float | None = None
    sources: tuple[str, ...] = ()
    counters: dict[str, SourceCounters] = field(default_factory=dict)
    resets: int = 0
    last_reset_reason: str | None = None
    nis_mean: float | None = None
    sigma_pos_m: Vec3 | None = None
    sigma_att_deg: Vec3 | None = None
    detail: dict[str, str] = field(default_factory=dict)
    problems: tuple[str, ...] = ()  # what the navigator found wrong with its sources
