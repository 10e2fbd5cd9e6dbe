"""Estimates and statuses -> the api_schema messages that leave the service."""

from __future__ import annotations

import json
import math
from json.encoder import encode_basestring_ascii as _str
from typing import Any

from api_schema.health import NavigatorHealth
from api_schema.pose import Attitude, Pose, Quaternion, Vector3
from fusion.types import Mode, NavEstimate, NavStatus

NOT_VALID_MODES = frozenset({Mode.INVALID.value, Mode.ALIGNING.value})


def _f(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None  # null: every JSON parser accepts it


def _values(e: NavEstimate) -> tuple[float, ...]:
    """The estimate's numbers in the message's order: position, velocity, quaternion,
    attitude, sigma of position and of attitude."""
    return (*e.pos_F, *e.vel_F, *e.quat_FB, *e.ypr_deg, *e.sigma_pos_m, *e.sigma_att_deg)


def pose_payload(
    e: NavEstimate, seq: int, mode: str | None = None, instance: str | None = None
) -> dict[str, Any]:
    """The Pose message of an estimate as plain JSON data; ``mode`` overrides the estimate's;
    ``instance`` (the publishing instance) is added last when given (replay has none)."""
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, yaw, pitch, roll, sx, sy, sz, sya, sp, sr = _values(e)
    d: dict[str, Any] = {
        "body": e.body,
        "seq": seq,
        "t": float(e.t),
        "position": {"x": _f(px), "y": _f(py), "z": _f(pz)},
        "velocity": {"x": _f(vx), "y": _f(vy), "z": _f(vz)},
        "attitude": {"yaw": _f(yaw), "pitch": _f(pitch), "roll": _f(roll)},
        "quaternion": {"w": _f(qw), "x": _f(qx), "y": _f(qy), "z": _f(qz)},
        "sigma_position": {"x": _f(sx), "y": _f(sy), "z": _f(sz)},
        "sigma_attitude": {"yaw": _f(sya), "pitch": _f(sp), "roll": _f(sr)},
        "mode": mode if mode is not None else Mode(e.mode).value,
        "sources": list(e.sources),
        "aiding_age": None if e.aiding_age_s is None else float(e.aiding_age_s),
    }
    if instance is not None:
        d["instance"] = instance
    return d


def pose_json(d: dict[str, Any]) -> bytes:
    return json.dumps(d, separators=(",", ":")).encode()


def _num(x: float) -> str:
    x = float(x)
    return repr(x) if math.isfinite(x) else "null"


def pose_bytes(e: NavEstimate, seq: int, mode: str | None = None) -> bytes:
    """``pose_json(pose_payload(e, seq, mode))``, byte for byte, without the dict and the
    JSON encoder (replay writes one per published pose)."""
    t = float(e.t)
    age = e.aiding_age_s
    if not math.isfinite(t) or (age is not None and not math.isfinite(float(age))):
        return pose_json(pose_payload(e, seq, mode))  # NaN / Infinity as json writes them
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, yaw, pitch, roll, sx, sy, sz, sya, sp, sr = _values(e)
    m = mode if mode is not None else Mode(e.mode).value
    n = _num
    return (
        f'{{"body":{_str(e.body)},"seq":{int(seq)!r},"t":{t!r},'
        f'"position":{{"x":{n(px)},"y":{n(py)},"z":{n(pz)}}},'
        f'"velocity":{{"x":{n(vx)},"y":{n(vy)},"z":{n(vz)}}},'
        f'"attitude":{{"yaw":{n(yaw)},"pitch":{n(pitch)},"roll":{n(roll)}}},'
        f'"quaternion":{{"w":{n(qw)},"x":{n(qx)},"y":{n(qy)},"z":{n(qz)}}},'
        f'"sigma_position":{{"x":{n(sx)},"y":{n(sy)},"z":{n(sz)}}},'
        f'"sigma_attitude":{{"yaw":{n(sya)},"pitch":{n(sp)},"roll":{n(sr)}}},'
        f'"mode":{_str(m)},"sources":[{",".join(_str(x) for x in e.sources)}],'
        f'"aiding_age":{"null" if age is None else repr(float(age))}}}'
    ).encode()


def pose_model(d: dict[str, Any]) -> Pose:
    """The Pose model of a payload (no validation: the payload came from an estimate)."""
    return Pose.model_construct(
        body=d["body"],
        seq=d["seq"],
        t=d["t"],
        position=Vector3.model_construct(**d["position"]),
        velocity=Vector3.model_construct(**d["velocity"]),
        attitude=Attitude.model_construct(**d["attitude"]),
        quaternion=Quaternion.model_construct(**d["quaternion"]),
        sigma_position=Vector3.model_construct(**d["sigma_position"]),
        sigma_attitude=Attitude.model_construct(**d["sigma_attitude"]),
        mode=d["mode"],
        sources=list(d["sources"]),
        aiding_age=d["aiding_age"],
        instance=d.get("instance"),
    )


def pose_dict(p: Pose) -> dict[str, Any]:
    return p.model_dump(mode="json")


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
