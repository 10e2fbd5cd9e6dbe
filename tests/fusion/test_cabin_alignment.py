"""The cabin navigator's alignment starts: from the antennas of one epoch, and inertial."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose

from fusion import earth
from fusion.cabin_alignment import antenna_start, inertial_start
from fusion.cabin_config import CabinNavigatorConfig
from fusion.measurements import Stacked
from fusion.rotation import mat_from_quat, mat_from_ypr, rotvec_from_mat
from fusion.types import ImuSample

CFG = CabinNavigatorConfig()
C_NI = mat_from_ypr(0.8, 0.04, -0.03)
LEVERS = {
    "a": np.array([5.0, 0.0, 1.0]),
    "b": np.array([-2.5, 4.3, 1.0]),
    "c": np.array([-2.5, -4.3, 1.0]),
    "d": np.array([0.0, 0.0, 2.0]),
}


def _fixes(vel: tuple[float, float] | None) -> dict[str, tuple]:  # type: ignore[type-arg]
    frame = earth.FastFrame()
    pos_F = np.array([1.0, -2.0, -160.0])
    mat_Fn = frame.mat_Fn(*frame.F_to_geodetic(pos_F)[:2])
    out = {}
    for n, lever in LEVERS.items():
        lat, lon, h = frame.F_to_geodetic(pos_F + mat_Fn @ (C_NI @ lever))
        out[n] = (lat, lon, h, (0.005, 0.005, 0.01), vel)
    return out


def test_antenna_start_leaves_out_an_antenna_whose_baseline_is_wrong() -> None:
    fixes = _fixes(None)
    assert len(fixes) >= 4
    st = antenna_start(CFG, fixes, LEVERS)
    assert st is not None and st.excluded == ()
    # 8 cm up on the centre antenna (8 sigma; on the outer ones a tilt would take most of it)
    lat, lon, h, sig, vel = fixes["d"]
    fixes["d"] = (lat, lon, h + 0.08, sig, vel)
    st = antenna_start(CFG, fixes, LEVERS)
    assert st is not None and st.excluded == ("d",)
    assert np.max(np.abs(rotvec_from_mat(mat_from_quat(st.quat_ni) @ C_NI.T))) < 1e-6


def test_antenna_start_needs_three_antennas_and_finds_the_attitude() -> None:
    fixes = _fixes(None)
    assert antenna_start(CFG, {n: fixes[n] for n in ("a", "b")}, LEVERS) is None
    st = antenna_start(CFG, fixes, LEVERS)
    assert st is not None
    assert np.max(np.abs(rotvec_from_mat(mat_from_quat(st.quat_ni) @ C_NI.T))) < 1e-6
    assert st.vel_n == (0.0, 0.0, 0.0)
    # the attitude's sigma: three times what the fixes' sigmas give over the baselines,
    # at most init_sigma_att_deg
    sa = np.sqrt(np.diag(st.P0)[0:3])
    d = np.array(list(LEVERS.values())) @ C_NI.T
    d = d - d.mean(0)
    want = 3.0 * np.array(
        [0.01 / math.sqrt(np.sum(d[:, 1] ** 2)), 0.01 / math.sqrt(np.sum(d[:, 0] ** 2)),
         0.005 / math.sqrt(np.sum(d[:, :2] ** 2))]
    )  # fmt: skip
    assert_allclose(sa, np.minimum(want, math.radians(CFG.init_sigma_att_deg)), rtol=1e-9)
    assert np.all(sa < math.radians(CFG.init_sigma_att_deg))
    assert_allclose(np.diag(st.P0)[3:6], CFG.init_sigma_vel_mps**2)
    # with the antennas' velocity, the start has it, more tightly
    st = antenna_start(CFG, _fixes((0.03, -0.01)), LEVERS)
    assert st is not None
    assert st.vel_n == (0.03, -0.01, 0.0)
    assert_allclose(np.diag(st.P0)[3:6], min(CFG.init_sigma_vel_mps, 0.1) ** 2)


def test_inertial_start_on_a_still_base() -> None:
    frame = earth.FastFrame()
    lat, lon, h = frame.lat0, frame.lon0, frame.h0
    dt = 0.01
    w_i = C_NI.T @ earth.earth_rate_n(lat)
    f_i = C_NI.T @ np.array([0.0, 0.0, earth.gravity(lat, h)])
    buf = [
        ImuSample(k * dt, dt, tuple((w_i * dt).tolist()), tuple((f_i * dt).tolist()))  # type: ignore[arg-type]
        for k in range(1, 3001)
    ]
    st, still = inertial_start(CFG, buf, lat, lon, h)
    assert (st.lat, st.lon, st.h, st.vel_n) == (lat, lon, h, (0.0, 0.0, 0.0))
    # the start frame is inertial: the Earth has turned 30 s worth (2e-3 rad) since
    assert np.max(np.abs(rotvec_from_mat(mat_from_quat(st.quat_ni) @ C_NI.T))) < 5e-3
    assert_allclose(np.sqrt(np.diag(st.P0)[0:3]), np.radians([2.0, 2.0, 20.0]))
    assert isinstance(still, Stacked)
