"""A-B rotator and Stewart leg encoder message (``<prefix>/stewart/actuators``)."""

from __future__ import annotations

import math

from pydantic import BaseModel, Field, field_validator


class ActuatorState(BaseModel):
    t: float = Field(description="UTC POSIX seconds")
    ab_deg: tuple[float, float] = Field(description="A and B rotator angles, deg")
    legs_m: tuple[float, float, float, float, float, float] = Field(
        description="Stewart leg lengths l1..l6, m"
    )

    @field_validator("ab_deg", "legs_m")
    @classmethod
    def _finite(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not all(math.isfinite(x) for x in v):
            raise ValueError("values must be finite")
        return v
