"""The pose message on ``<prefix>/cabin/pose`` and ``<prefix>/stewart/pose``."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

ModeName = Literal["aligning", "gnss_ins", "ts_ins", "kinematic", "ins_only", "invalid"]
BodyName = Literal["cabin", "stewart"]


class Frozen(BaseModel):
    """A message part that is never changed once made (and so can be hashed)."""

    model_config = ConfigDict(frozen=True)


class Vector3(Frozen):
    x: float
    y: float
    z: float


class Quaternion(Frozen):
    """Unit quaternion (w, x, y, z) of C_B^F."""

    w: float
    x: float
    y: float
    z: float


class Attitude(Frozen):
    """3-1-2 Euler angles of C_B^F = Rz(yaw) Rx(pitch) Ry(roll), degrees."""

    yaw: float
    pitch: float
    roll: float


class Pose(Frozen):
    """A body's position and attitude in the FAST frame F (DESIGN §2, §6)."""

    body: BodyName
    seq: int = Field(
        ge=0,
        description="message counter per body, +1 per new pose; a repeat of the last pose "
        "with mode invalid (no new estimate for a while) keeps its seq",
    )
    t: float = Field(description="time of validity, UTC POSIX seconds")
    position: Vector3 = Field(description="m, in F")
    velocity: Vector3 = Field(description="m/s, in F")
    attitude: Attitude = Field(description="deg")
    quaternion: Quaternion
    sigma_position: Vector3 = Field(description="1-sigma, m")
    sigma_attitude: Attitude = Field(description="1-sigma, deg")
    mode: ModeName
    sources: list[str] = Field(default_factory=list, description="aiding sensors in use")
    aiding_age: float | None = Field(
        default=None, description="s since the newest accepted aiding measurement"
    )
    instance: str | None = Field(
        default=None,
        description="the FeedNav instance that published this pose (output.instance); with a "
        "primary and a standby it changes at a takeover. Absent from replays and older senders",
    )
