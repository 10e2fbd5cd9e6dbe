"""Pose messages: the replay's direct JSON writer gives json.dumps' bytes."""

from __future__ import annotations

import dataclasses
import json
import math

from fusion.types import Mode, NavEstimate
from service.messages import pose_bytes, pose_json, pose_payload


def _estimate() -> NavEstimate:
    return NavEstimate(
        t=1582615810.005,
        body="cabin",
        pos_F=(-7.705397669223458, -21.15, -160.09605880855997),
        vel_F=(1e-17, -0.0, 3.0),
        quat_FB=(0.99, -0.065, 0.023, -0.0018),
        ypr_deg=(-0.0383, -7.47, 2.63),
        sigma_pos_m=(0.001, math.nan, math.inf),
        sigma_att_deg=(0.01, 0.02, -math.inf),
        mode=Mode.GNSS_INS,
        sources=("gnss1", 'odd\u00e9"name'),
        aiding_age_s=0.05,
    )


def test_pose_bytes_is_pose_json_of_the_payload() -> None:
    e = _estimate()
    variants = [
        e,
        dataclasses.replace(e, aiding_age_s=None, sources=(), mode=Mode.TS_INS),
        dataclasses.replace(e, t=math.nan),
        dataclasses.replace(e, aiding_age_s=math.inf),
        dataclasses.replace(e, pos_F=(1e300, -1e-300, 12345678901234567.0)),
    ]
    for v in variants:
        for mode in (None, "invalid"):
            got = pose_bytes(v, 7, mode)
            assert got == pose_json(pose_payload(v, 7, mode))
    d = json.loads(pose_bytes(e, 3))
    assert d["seq"] == 3 and d["sigma_position"]["y"] is None
    assert d["sources"][1] == 'odd\u00e9"name'
