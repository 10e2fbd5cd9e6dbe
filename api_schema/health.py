"""The health document: ``GET /health`` and ``<prefix>/health`` at 1 Hz."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from api_schema.pose import BodyName, ModeName

RoleName = Literal["single", "primary", "standby", "gateway"]


class SensorHealth(BaseModel):
    name: str
    kind: str
    body: BodyName | None = None
    connected: bool
    state: str = Field(description="connecting, connected, backoff, stopped")
    bytes_rx: int = 0
    frames: int = 0
    bad_frames: dict[str, int] = Field(default_factory=dict, description="dropped, by reason")
    flagged: dict[str, int] = Field(
        default_factory=dict,
        description="counted remarks, by reason (sequence gaps, invalid fields, return codes)",
    )
    last_sample_age: float | None = Field(default=None, description="s")
    rate_hz: float | None = Field(default=None, description="measured over the last seconds")
    nominal_rate_hz: float | None = None
    reconnects: int = 0
    used: int = Field(default=0, description="measurements the filter accepted")
    rejected_outliers: int = Field(default=0, description="refused by the innovation gate")
    refused_quality: int = Field(default=0, description="refused for fix quality / return code")
    too_old: int = 0
    ok: bool = True
    problem: str | None = None


class NavigatorHealth(BaseModel):
    body: BodyName
    mode: ModeName
    mode_since: float | None = None
    sources: list[str] = Field(default_factory=list)
    sigma_position_m: tuple[float, float, float] | None = None
    sigma_attitude_deg: tuple[float, float, float] | None = None
    resets: int = 0
    last_reset_reason: str | None = None
    nis_mean: float | None = None
    detail: dict[str, str] = Field(default_factory=dict)


class Health(BaseModel):
    t: float
    instance: str
    ready: bool
    uptime_s: float
    role: RoleName = Field(
        "single",
        description="how the process was started: single (publishes alone), primary or "
        "standby (a failover pair: one publishes at a time), gateway (sensor links only)",
    )
    publishing: bool = Field(
        True, description="this process puts the poses on Zenoh now (the pair's active one)"
    )
    failover: dict[str, object] = Field(
        default_factory=dict,
        description="a pair's election: state, term, the publisher seen, takeovers",
    )
    navigators: list[NavigatorHealth]
    sensors: list[SensorHealth]
    zenoh: dict[str, object] = Field(default_factory=dict)
    capture: dict[str, object] = Field(default_factory=dict)
    fusion: dict[str, object] = Field(
        default_factory=dict, description="fusion task: samples, queue drops, longest step (s)"
    )
    problems: list[str] = Field(default_factory=list)
