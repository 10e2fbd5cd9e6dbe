"""FeedNav's configuration: one TOML file (DESIGN §6), validated whole by these models.

Every number the service or the simulator uses lives here with its default; units are in
the field names (``_m``, ``_deg``, ``_s``, ``_hz``). Positions are in F unless the field says
which body frame (c: cabin, s: Stewart platform, base: Stewart base).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, SecretStr, field_validator, model_validator

Vec3 = tuple[float, float, float]
BodyName = Literal["cabin", "stewart"]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_default=True)


def _finite(v: tuple[float, ...]) -> tuple[float, ...]:
    if not all(math.isfinite(x) for x in v):
        raise ValueError("values must be finite")
    return v


class Mounting(Strict):
    """An IMU's (or other sensor's) placement on its body."""

    rotation_deg: Vec3 = Field(
        (0.0, 0.0, 0.0),
        description="yaw, pitch, roll (3-1-2) of the sensor frame in the body frame, deg",
    )
    lever_arm_m: Vec3 = Field((0.0, 0.0, 0.0), description="sensor origin in the body frame, m")


class ImuSpec(Strict):
    """Data-sheet errors of a SINS (seed paper Table 1)."""

    gyro_arw_deg_rt_h: float = Field(0.001, gt=0)
    gyro_bias_instability_deg_h: float = Field(0.01, gt=0)
    gyro_bias_repeatability_deg_h: float = Field(0.01, ge=0)
    gyro_bias_corr_time_s: float = Field(3600.0, gt=0)
    gyro_scale_ppm: float = Field(20.0, ge=0)
    gyro_range_deg_s: float = Field(400.0, gt=0)
    accel_vrw_ug_rt_hz: float = Field(10.0, gt=0, description="not in Table 1; a typical value")
    accel_bias_ug: float = Field(100.0, ge=0)
    accel_bias_instability_ug: float = Field(100.0, gt=0)
    accel_bias_corr_time_s: float = Field(3600.0, gt=0)
    accel_scale_ppm: float = Field(100.0, ge=0)
    accel_range_g: float = Field(50.0, gt=0)


class SensorBase(Strict):
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]{1,32}$")
    transport: str = Field(
        description="udp://HOST:PORT (listen), tcp://HOST:PORT (connect), "
        "serial:///dev/ttyX?baud=N, or zenoh:KEY"
    )
    enabled: bool = True

    @field_validator("transport")
    @classmethod
    def _scheme(cls, v: str) -> str:
        if not v.startswith(("udp://", "tcp://", "serial://", "zenoh:")):
            raise ValueError("transport must start with udp://, tcp://, serial:// or zenoh:")
        return v


class ImuSensor(SensorBase):
    kind: Literal["imu"] = "imu"
    protocol: Literal["kvh"] = "kvh"
    body: BodyName
    rate_hz: float = Field(200.0, gt=0, le=1000)
    reorder_frames: int = Field(
        2,
        ge=0,
        le=16,
        description="frames a UDP datagram may arrive after its successor and still be used in "
        "sequence order (0: dropped as out_of_order); frames are held only behind a missing "
        "one, at most this many frame periods; lost frames are then bridged by interpolation",
    )
    mounting: Mounting = Mounting()
    spec: ImuSpec = ImuSpec()


class GnssSensor(SensorBase):
    kind: Literal["gnss"] = "gnss"
    protocol: Literal["nmea"] = "nmea"
    body: Literal["cabin"] = "cabin"
    rate_hz: float = Field(20.0, gt=0, le=100)
    antenna_c_m: Vec3 = Field(description="antenna phase centre in the cabin frame c, m")
    group: str = Field("A", description="receiver group; each group backs up the other")
    latency_s: float = Field(0.05, ge=0, le=1.0, description="expected receive latency")

    _v = field_validator("antenna_c_m")(_finite)


class TotalStationSensor(SensorBase):
    kind: Literal["total_station"] = "total_station"
    protocol: Literal["geocom"] = "geocom"
    body: Literal["stewart"] = "stewart"
    station_F_m: Vec3 = Field(description="instrument centre in F, m")
    hz_zero_azimuth_deg: float = Field(
        0.0, description="azimuth (clockwise from north) of the instrument's Hz = 0 direction"
    )
    prism: str = Field(description="name of the prism it tracks (geometry.prisms_s_m)")
    instrument_delay_s: float = Field(
        0.010,
        ge=0,
        le=1.0,
        description="delay from a measurement to the reply that first carries it, s "
        "(timing tracking with DistTime: the shortest; without: the mean); the starting "
        "value of the online calibration",
    )
    time_sigma_s: float = Field(
        0.002, ge=0, le=1.0, description="1-sigma of the observation time (latency jitter), s"
    )
    timing: Literal["tracking", "reply"] = Field(
        "tracking",
        description="tracking: angles measured at the call, the distance the newest the EDM "
        "finished (dated by DistTime, else by its first reply); reply: both measured "
        "instrument_delay_s before the reply (one measuring cycle per call)",
    )
    measure_rpc: Literal["full", "simple"] = Field(
        "full",
        description="full: TMC_GetFullMeas (2167, dates the distance; falls back to 2108 "
        "when the instrument lacks it); simple: TMC_GetSimpleMea (2108)",
    )
    poll_rate_hz: float = Field(
        10.0, ge=0, le=100, description="measurement requests per second at most (0: no limit)"
    )
    delay_sigma_s: float = Field(
        0.3,
        ge=0,
        le=2.0,
        description="1-sigma of instrument_delay_s before the online calibration has seen "
        "the prism move, s",
    )
    ppm_mode: Literal["service", "instrument"] = Field(
        "service",
        description="service: instrument ppm left at 0, FeedNav corrects; "
        "instrument: FeedNav sends TMC_SetAtmPpm",
    )
    crc: bool = Field(False, description="use GeoCOM's CRC-16 on requests and replies")
    reply_timeout_s: float = Field(
        4.0, gt=0, description="longer than the measuring cycle (2.4 s in the seed paper)"
    )
    poll_interval_s: float = Field(0.0, ge=0, description="pause between measurement requests")
    angle_sigma_arcsec: float = Field(0.5, gt=0)
    distance_sigma_mm: float = Field(0.5, gt=0)
    distance_sigma_ppm: float = Field(1.0, ge=0)

    _v = field_validator("station_F_m")(_finite)


class WeatherSensor(SensorBase):
    kind: Literal["weather"] = "weather"
    protocol: Literal["wxt"] = "wxt"
    rate_hz: float = Field(1.0, gt=0)


class ActuatorSensor(SensorBase):
    kind: Literal["actuators"] = "actuators"
    protocol: Literal["actuator-json"] = "actuator-json"
    rate_hz: float = Field(50.0, gt=0)
    ab_sigma_arcsec: float = Field(0.4, gt=0)
    leg_sigma_mm: float = Field(1.0, gt=0)


Sensor = Annotated[
    ImuSensor | GnssSensor | TotalStationSensor | WeatherSensor | ActuatorSensor,
    Field(discriminator="kind"),
]


class Site(Strict):
    """The F frame's origin (DESIGN §2)."""

    origin_ecef_m: Vec3 = (-1668557.9202, 5506865.9640, 2744946.0867)
    name: str = "FAST"


class ABRotator(Strict):
    """A about the cabin x axis, then B about the rotated y axis, at a pivot in c."""

    pivot_c_m: Vec3 = (0.0, 0.0, -1.0)
    base_offset_m: Vec3 = Field(
        (0.0, 0.0, -0.5), description="Stewart base origin from the pivot, in the rotated frame"
    )
    a_limit_deg: float = Field(40.0, gt=0)
    b_limit_deg: float = Field(40.0, gt=0)


def _ring(radius: float, angles_deg: tuple[float, ...], z: float) -> list[Vec3]:
    return [
        (
            round(radius * math.cos(math.radians(a)), 6),
            round(radius * math.sin(math.radians(a)), 6),
            z,
        )
        for a in angles_deg
    ]


_BASE_ANGLES = (15.0, 105.0, 135.0, 225.0, 255.0, 345.0)
_PLATFORM_ANGLES = (45.0, 75.0, 165.0, 195.0, 285.0, 315.0)


class StewartGeometry(Strict):
    """Six legs from base joints (base frame) to platform joints (s frame)."""

    base_joints_m: list[Vec3] = Field(default_factory=lambda: _ring(2.5, _BASE_ANGLES, 0.0))
    platform_joints_m: list[Vec3] = Field(default_factory=lambda: _ring(1.5, _PLATFORM_ANGLES, 0.0))
    home_s_in_base_m: Vec3 = Field(
        (0.0, 0.0, -2.1803), description="platform origin in the base frame at home (legs 2.6 m)"
    )
    leg_min_m: float = Field(2.0, gt=0)
    leg_max_m: float = Field(3.2, gt=0)
    max_inclination_deg: float = Field(30.0, gt=0, le=60)

    @model_validator(mode="after")
    def _six(self) -> StewartGeometry:
        if len(self.base_joints_m) != 6 or len(self.platform_joints_m) != 6:
            raise ValueError("a Stewart platform has six base and six platform joints")
        if self.leg_min_m >= self.leg_max_m:
            raise ValueError("leg_min_m must be below leg_max_m")
        return self


class Geometry(Strict):
    reflector_radius_m: float = Field(300.0, gt=0)
    focal_length_m: float = Field(138.33, gt=0)
    max_zenith_deg: float = Field(40.0, gt=0, le=60)
    cabin_max_inclination_deg: float = Field(15.0, gt=0, le=45)
    ab_rotator: ABRotator = ABRotator()
    stewart: StewartGeometry = StewartGeometry()
    prisms_s_m: dict[str, Vec3] = Field(
        default_factory=lambda: {
            "p1": (0.0, 0.0, -0.4),
            "p2": (1.2 * math.cos(math.radians(210)), 1.2 * math.sin(math.radians(210)), -0.4),
            "p3": (1.2 * math.cos(math.radians(330)), 1.2 * math.sin(math.radians(330)), -0.4),
        },
        description="prism centres in the Stewart frame s, m",
    )

    @property
    def focal_radius_m(self) -> float:
        return self.reflector_radius_m - self.focal_length_m


class FilterTuning(Strict):
    gate_probability: float = Field(
        0.9999, gt=0.5, lt=1.0, description="chi-square gate on each innovation"
    )
    float_policy: Literal["refuse", "downweight", "accept"] = "downweight"
    float_sigma_m: float = Field(0.10, gt=0, description="1-sigma given to RTK float fixes")
    min_gnss_quality: int = Field(4, ge=1, le=5, description="GGA quality at least this")
    latency_horizon_s: float = Field(
        0.4, ge=0, le=2.0, description="measurements up to this old are applied at their time"
    )
    ts_latency_horizon_s: float = Field(
        0.7,
        ge=0,
        le=2.0,
        description="the same for total stations (a tracking EDM's distance is up to about "
        "0.5 s old when first reported)",
    )
    coarse_align_s: float = Field(5.0, gt=0)
    fine_align_s: float = Field(60.0, ge=0)
    gnss_timeout_s: float = Field(1.0, gt=0, description="no GNSS this long: ins_only")
    ts_timeout_s: float = Field(6.0, gt=0, description="no TS this long: kinematic")
    imu_timeout_s: float = Field(0.1, gt=0, description="no IMU this long: invalid")
    ins_only_limit_s: float = Field(
        60.0, gt=0, description="coasting longer than this, or sigma past the limits: invalid"
    )
    max_sigma_position_m: float = Field(0.05, gt=0)
    max_sigma_attitude_deg: float = Field(0.5, gt=0)
    gnss_ins_max_sigma_position_m: float = Field(
        0.0075,
        gt=0,
        description="the cabin in gnss_ins or ins_only with a position sigma past this is "
        "invalid (its 15 mm requirement at two sigma)",
    )
    gnss_ins_max_sigma_attitude_deg: float = Field(
        0.05, gt=0, description="the same for its attitude (0.1 deg at two sigma)"
    )
    ts_ins_max_sigma_position_m: float = Field(
        0.0015,
        gt=0,
        description="the Stewart in ts_ins with a position sigma past this is invalid (its "
        "3 mm requirement at two sigma)",
    )
    ts_ins_max_sigma_attitude_deg: float = Field(
        0.05, gt=0, description="the same for its attitude (0.1 deg at two sigma)"
    )
    nees_window: int = Field(
        200,
        ge=10,
        description="antenna innovations in the cabin's consistency window (sigma inflation, "
        "reset)",
    )
    gnss_error_model: Literal["gauss_markov", "white"] = Field(
        "gauss_markov",
        description="gauss_markov: each antenna's time-correlated error as three filter states "
        "(E, N, U); white: fixes applied as white noise, sigmas floored by the correlated part",
    )
    gnss_sigma_mm: Vec3 = Field(
        (6.0, 6.0, 8.5),
        description="1-sigma error E, N, U of an RTK-fixed antenna position, mm (seed paper "
        "Table 2); also the sigma of a fix without GST",
    )
    gnss_white_share: float = Field(
        0.5, ge=0.0, le=1.0, description="share of that variance that is white noise"
    )
    gnss_corr_time_s: float = Field(
        60.0, gt=0, le=3600, description="correlation time of the rest (Gauss-Markov), s"
    )
    smoother: bool = Field(False, description="also write an RTS-smoothed trajectory on replay")


class ZenohOutput(Strict):
    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    key_prefix: str = Field("fast/feed", pattern=r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$")
    pose_rate_hz: float = Field(50.0, gt=0, le=1000)
    health_rate_hz: float = Field(1.0, gt=0, le=10)
    instance: str = Field("feednav-1", pattern=r"^[A-Za-z0-9_-]{1,64}$")
    username: str | None = Field(
        None, description="Zenoh user-password authentication: user name (router ACL subject)"
    )
    password_file: str | None = Field(None, description="file whose first line is the password")
    password_env: str = Field(
        "FEEDNAV_ZENOH_PASSWORD", description="environment variable with the password"
    )
    role: Literal["single", "primary", "standby"] = Field(
        "single",
        description="single: publish alone; primary or standby: a failover pair that fuses "
        "both and publishes one at a time (feednav run --role)",
    )
    lease_ms: int = Field(
        10000,
        ge=100,
        le=600000,
        description="Zenoh lease announced by this session, ms: silent this long, it is gone "
        "and its liveliness tokens with it (a failover pair: 100, a hung or cut-off publisher "
        "then loses its seat within about 0.1 s)",
    )


class RestConfig(Strict):
    host: str = "127.0.0.1"
    port: int = Field(8080, ge=0, le=65535)
    api_key_env: str = Field("FEEDNAV_API_KEY", description="environment variable with the key")
    api_key_file: str | None = Field(None, description="file whose first line is the key")
    api_key: SecretStr | None = Field(None, description="inline key (prefer env or file)")
    max_body_bytes: int = Field(262144, gt=0)
    stream_rate_hz: float = Field(5.0, gt=0, le=10)


class CaptureConfig(Strict):
    enabled: bool = True
    directory: str = "captures"
    flush_interval_s: float = Field(0.2, gt=0, le=10)
    fsync: bool = True


class FeedNavConfig(Strict):
    """The whole configuration file."""

    site: Site = Site()
    geometry: Geometry = Geometry()
    sensors: list[Sensor] = Field(default_factory=list)
    filter: FilterTuning = FilterTuning()
    output: ZenohOutput = ZenohOutput()
    rest: RestConfig = RestConfig()
    capture: CaptureConfig = CaptureConfig()

    @model_validator(mode="after")
    def _consistent(self) -> FeedNavConfig:
        names = [s.name for s in self.sensors]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"sensor names must be unique; repeated: {', '.join(dup)}")
        for s in self.sensors:
            if isinstance(s, TotalStationSensor) and s.prism not in self.geometry.prisms_s_m:
                raise ValueError(
                    f"sensors.{s.name}.prism: {s.prism!r} is not in geometry.prisms_s_m"
                )
        imus = [s for s in self.sensors if isinstance(s, ImuSensor) and s.enabled]
        for body in ("cabin", "stewart"):
            if sum(1 for s in imus if s.body == body) > 1:
                raise ValueError(f"at most one enabled IMU per body; {body} has more")
        return self

    def sensors_of(self, kind: str) -> list[Sensor]:
        return [s for s in self.sensors if s.kind == kind and s.enabled]


# Fields whose change needs a restart of the service (reported by PUT /config).
RESTART_FIELDS: tuple[str, ...] = ("sensors", "output", "rest", "capture", "site")
