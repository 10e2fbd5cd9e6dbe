"""Station frames on their own vertical, Hz/V/range prediction and Jacobians."""

from __future__ import annotations

import math

import numpy as np
import pytest

from api_schema.defaults import STATION_PIERS, station_position_F
from fusion.atmosphere import reported_distance
from fusion.earth import FastFrame
from fusion.ts_measurements import (
    make_station,
    observe,
    position_from_observation,
    predict,
    residual,
)

FRAME = FastFrame()
PRISM = np.array([5.0, -12.0, -159.0])


def _station(i: int = 3, hz0: float = 37.0):  # type: ignore[no-untyped-def]
    return make_station(FRAME, f"ts{i + 1}", station_position_F(*STATION_PIERS[i]), hz0, "p1")


def test_station_vertical_is_the_ellipsoid_normal_not_F_z() -> None:
    st = _station(3)  # 230 m from the F origin
    up_F = st.mat_Ft[:, 2]
    tilt = math.degrees(math.acos(up_F[2]))
    assert tilt == pytest.approx(230.0 / 6.37e6 * 180 / math.pi, rel=0.02)  # ~0.002 deg
    # and it leans away from the origin (the normal turns with the position on the ellipsoid)
    horiz = np.array(st.pos_F[:2]) / np.linalg.norm(st.pos_F[:2])
    assert float(np.dot(up_F[:2], horiz)) > 0.0


def test_hz_is_clockwise_from_the_zero_azimuth() -> None:
    st = _station(0, hz0=90.0)  # Hz = 0 looks east
    east = st.pos_F + np.array([50.0, 0.0, 0.0])
    north = st.pos_F + np.array([0.0, 50.0, 0.0])
    assert observe(st, east)[0] == pytest.approx(0.0, abs=1e-4) or observe(st, east)[0] == (
        pytest.approx(2 * math.pi, abs=1e-4)
    )
    assert observe(st, north)[0] == pytest.approx(math.radians(270.0), abs=1e-4)
    up = st.pos_F + st.mat_Ft[:, 2] * 10
    assert observe(st, up)[1] == pytest.approx(0.0, abs=1e-6)


def test_observe_and_polar_fix_round_trip() -> None:
    for i in range(6):
        st = _station(i, hz0=37.0 * (i + 1))
        hz, v, d = observe(st, PRISM)
        np.testing.assert_allclose(position_from_observation(st, hz, v, d), PRISM, atol=1e-9)


def test_jacobian_matches_finite_differences() -> None:
    st = _station(2, hz0=111.0)
    p0 = predict(st, PRISM)
    num = np.zeros((3, 3))
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = 1e-4
        a, b = predict(st, PRISM + dp), predict(st, PRISM - dp)
        num[:, k] = [(a.hz - b.hz) / 2e-4, (a.v - b.v) / 2e-4, (a.slope - b.slope) / 2e-4]
    np.testing.assert_allclose(p0.jac_F, num, rtol=1e-6, atol=1e-12)


def test_residual_corrects_the_atmosphere_and_wraps_hz() -> None:
    st = _station(1, hz0=0.0)
    hz, v, d = observe(st, PRISM)
    rep = reported_distance(d, 0.0, 38.0)
    r = residual(st, PRISM, hz, v, rep, 0.0, 38.0)
    np.testing.assert_allclose(r.z, 0.0, atol=1e-9)
    r_unc = residual(st, PRISM, hz, v, rep, 0.0, None, use_angles=False)
    assert r_unc.z[0] == pytest.approx(-d * 38e-6, rel=1e-3)
    assert r_unc.H_F.shape == (1, 3)
    # an Hz reading just past 2 pi of a prediction near 0 is a small innovation
    r2 = residual(st, PRISM, (hz + 2 * math.pi - 1e-6), v, rep, 0.0, 38.0, use_range=False)
    assert abs(r2.z[0]) < 1e-5


def _prism_state(t: float, pos_F: np.ndarray, vel_n: np.ndarray):  # type: ignore[no-untyped-def]
    from scipy.spatial.transform import Rotation

    from fusion.measurements import NominalState

    lat, lon, h = FRAME.F_to_geodetic(pos_F)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    return NominalState(
        t, lat, lon, h, vel_n, q, Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix(),
        np.zeros(3), np.zeros(3), np.zeros(3),
    )  # fmt: skip


def test_a_dating_state_column_is_the_prediction_moving_along_the_velocity() -> None:
    """With a station's dating error as a filter state (``time_col``), its column of H is
    minus the rate of each row: the numerical derivative of the predicted Hz, V and slope as
    the prism moves along the state's velocity (predicted - measured convention), and the
    other columns are those of the model without the state."""
    from fusion.ts_measurements import TsObservationModel

    st = _station(4, hz0=75.0)
    vel_n = np.array([0.3, -0.25, 0.05])  # m/s, ENU: a source change
    pos = PRISM.copy()
    hz, v, d = observe(st, pos)
    base = {"frame": FRAME, "station": st, "lever_i": np.zeros(3), "hz_rad": hz, "v_rad": v}
    kw = dict(base, slope_reported_m=d, ppm_set=0.0, ppm_atm=0.0)
    plain = TsObservationModel(**kw).evaluate(_prism_state(1.0, pos, vel_n))
    m = TsObservationModel(**kw, time_col=17, n_cols=21).evaluate(_prism_state(1.0, pos, vel_n))
    assert plain is not None and m is not None and m.H.shape == (3, 21)
    np.testing.assert_array_equal(m.H[:, :15], plain.H)
    assert not np.any(m.H[:, 15:17]) and not np.any(m.H[:, 18:])
    dt = 1e-3
    lat, lon, _ = FRAME.F_to_geodetic(pos)
    step_F = FRAME.mat_Fn(lat, lon) @ vel_n * dt
    later = TsObservationModel(**kw).evaluate(_prism_state(1.0, pos + step_F, vel_n))
    assert later is not None
    # z = predicted - measured: the prediction's change per second of motion
    np.testing.assert_allclose(-m.H[:, 17], (later.z - plain.z) / dt, rtol=1e-4, atol=1e-12)


@pytest.mark.parametrize(
    ("use_angles", "use_range", "time_col", "ppm_atm"),
    [
        (True, True, None, 38.0),
        (True, False, 17, 38.0),
        (False, True, 18, None),
        (True, True, 20, 0.0),
    ],
)
def test_the_compiled_rows_are_the_numpy_reference(
    use_angles: bool, use_range: bool, time_col: int | None, ppm_atm: float | None
) -> None:
    """``TsObservationModel.evaluate`` (the compiled ``ts_rows``) against the numpy functions
    it replaced: ``residual`` through the prism's lever arm, H = H_F [mat_Fn skew(arm), 0,
    mat_Fn mat_pos] and R with the dating's smear along the rates and the ppm term, for an
    attitude that is not level and a lever arm that is not zero."""
    from scipy.spatial.transform import Rotation

    from fusion.measurements import NominalState
    from fusion.rotation import skew
    from fusion.ts_measurements import TsObservationModel

    st = _station(2, hz0=-20.0)
    rot = Rotation.from_euler("zyx", [0.7, 0.05, -0.08])
    C = rot.as_matrix()
    q = rot.as_quat()[[3, 0, 1, 2]]
    lever = np.array([1.2, -0.8, 0.35])
    vel_n = np.array([0.3, -0.25, 0.05])
    lat, lon, h = FRAME.F_to_geodetic(PRISM)
    s = NominalState(1.0, lat, lon, h, vel_n, q, C, np.zeros(3), np.zeros(3), np.zeros(3))
    hz, v, d = observe(st, PRISM + np.array([0.01, -0.02, 0.005]))
    rep = reported_distance(d, 5.0, 0.0 if ppm_atm is None else ppm_atm)
    n_cols = 15 if time_col is None else 21
    m = TsObservationModel(
        FRAME, st, lever, hz + 1e-5, v - 2e-5, rep, 5.0, ppm_atm, ppm_sigma=12.0,
        sigma_scale=1.5, use_angles=use_angles, use_range=use_range, time_col=time_col,
        n_cols=n_cols, sigma_time_s=2e-3,
    )  # fmt: skip
    got = m.evaluate(s)
    assert got is not None
    men = s.mat_en()
    arm = C @ lever
    prism_F = FRAME.ecef_to_F(s.pos_ecef() + men @ arm)
    r = residual(st, prism_F, hz + 1e-5, v - 2e-5, rep, 5.0, ppm_atm, use_angles, use_range)
    mat_Fn = FRAME.mat_eF.T @ men
    h_prism = np.zeros((3, n_cols))
    h_prism[:, 0:3] = mat_Fn @ skew(arm)
    h_prism[:, 6:9] = mat_Fn @ s.mat_pos_m()
    rates = r.H_F @ (mat_Fn @ vel_n)
    H = r.H_F @ h_prism
    if time_col is not None:
        H[:, time_col] = -rates
    R = r.R * 1.5**2 + np.outer(rates * 2e-3, rates * 2e-3)
    if use_range:
        R[-1, -1] += (12.0 * 1e-6 * r.slope_true_m) ** 2
    np.testing.assert_allclose(got.z, -r.z, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(got.H, H, rtol=1e-12, atol=1e-12 * np.abs(H).max())
    np.testing.assert_allclose(got.R, R, rtol=1e-12, atol=0.0)
    assert m.rates is not None
    np.testing.assert_allclose(m.rates, rates, rtol=1e-12, atol=1e-15)
    names = [b[0] for b in got.blocks]
    assert names == ["ts.angles"] * use_angles + ["ts.range"] * use_range
