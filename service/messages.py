"""Estimates and statuses -> the api_schema messages that leave the service."""

from __future__ import annotations

import json
import math
from typing import Any

from api_schema.health import NavigatorHealth
from api_schema.pose import Attitude, Pose, Quaternion, Vector3
from fusion.types import Mode, NavEstimate, NavStatus

NOT_VALID_MODES = frozenset({Mode.INVALID.value, Mode.ALIGNING.value})


def _f(x: float) -> float:
    return float(x) if math.isfinite(x) else float("nan")


def pose_from_estimate(e: NavEstimate, seq: int, mode: str | None = None) -> Pose:
    """The Pose message of an estimate; ``mode`` overrides the estimate's (watchdog)."""
    px, py, pz = e.pos_F
    vx, vy, vz = e.vel_F
    qw, qx, qy, qz = e.quat_Fb
    yaw, pitch, roll = e.ypr_deg
    sx, sy, sz = e.sigma_pos_m
    sya, sp, sr = e.sigma_att_deg
    m = mode if mode is not None else Mode(e.mode).value
    return Pose.model_construct(
        body=e.body,  # type: ignore[arg-type]
        seq=seq,
        t=float(e.t),
        position=Vector3.model_construct(x=_f(px), y=_f(py), z=_f(pz)),
        velocity=Vector3.model_construct(x=_f(vx), y=_f(vy), z=_f(vz)),
        attitude=Attitude.model_construct(yaw=_f(yaw), pitch=_f(pitch), roll=_f(roll)),
        quaternion=Quaternion.model_construct(w=_f(qw), x=_f(qx), y=_f(qy), z=_f(qz)),
        sigma_position=Vector3.model_construct(x=_f(sx), y=_f(sy), z=_f(sz)),
        sigma_attitude=Attitude.model_construct(yaw=_f(sya), pitch=_f(sp), roll=_f(sr)),
        mode=m,  # type: ignore[arg-type]
        sources=list(e.sources),
        aiding_age=None if e.aiding_age_s is None else float(e.aiding_age_s),
    )


def pose_dict(p: Pose) -> dict[str, Any]:
    return p.model_dump(mode="json")


def pose_bytes(p: Pose) -> bytes:
    """Compact JSON; a NaN (never expected) becomes null so every parser accepts it."""
    return json.dumps(_nan_to_none(pose_dict(p)), separators=(",", ":")).encode()


def _nan_to_none(d: Any) -> Any:
    if isinstance(d, float):
        return d if math.isfinite(d) else None
    if isinstance(d, dict):
        return {k: _nan_to_none(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_nan_to_none(v) for v in d]
    return d


def is_valid_mode(mode: str) -> bool:
    return mode not in NOT_VALID_MODES


def navigator_health(st: NavStatus) -> NavigatorHealth:
    body = st.body if st.body in ("cabin", "stewart") else "cabin"
    return NavigatorHealth(
        body=body,
        mode=Mode(st.mode).value,
        mode_since=st.mode_since,
        sources=list(st.sources),
        sigma_position_m=st.sigma_pos_m,
        sigma_attitude_deg=st.sigma_att_deg,
        resets=st.resets,
        last_reset_reason=st.last_reset_reason,
        nis_mean=st.nis_mean,
        detail=dict(st.detail),
    )
