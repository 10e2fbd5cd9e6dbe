"""InsFilter: delayed measurements applied at their own time, per-block gating with counts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion import earth
from fusion.error_model import ImuErrorSpec, initial_covariance
from fusion.ins_filter import InsFilter, InsFilterConfig, block_nis
from fusion.measurements import AntennaPositions, PointPosition
from fusion.rotation import quat_from_mat
from fusion.types import ImuSample

from .fusion_truth import Motion, generate

LEVERS = {
    f"a{i}": np.array(
        [6.5 * math.cos(math.radians(60 * i)), 6.5 * math.sin(math.radians(60 * i)), 1.2]
    )
    for i in range(6)
}


def _setup(duration: float = 20.0):
    tr = generate(Motion(), duration, 100.0)
    ff = tr.frame
    p0, C0 = tr.imu_pose(np.array([0.0]))
    lat, lon, h = ff.F_to_geodetic(p0[0])
    Cn = ff.mat_Fn(lat, lon).T @ C0[0]
    spec = ImuErrorSpec()
    # start with errors: 3 cm position, 0.05 deg attitude
    rm, _ = earth.radii(lat)
    P0 = initial_covariance(spec, (1e-3,) * 3, 0.05, 0.05, lat, h)
    err = np.radians([0.03, -0.02, 0.05])
    from fusion.rotation import mat_from_rotvec

    q = quat_from_mat(mat_from_rotvec(-err) @ Cn)
    mk = lambda: InsFilter(  # noqa: E731
        InsFilterConfig(spec=spec), 0.0, lat + 0.03 / rm, lon, h - 0.02, (0, 0, 0), q, P0
    )
    return tr, mk


def _fixes(tr, t: float, outlier: str | None = None) -> AntennaPositions:
    fixes = {}
    for n, l in LEVERS.items():
        p = tr.point_F(np.array([t]), l)[0]
        if n == outlier:
            p = p + np.array([0.0, 0.0, 1.0])
        lat, lon, h = tr.frame.F_to_geodetic(p)
        fixes[n] = (lat, lon, h, np.array([0.006, 0.006, 0.0085]))
    return AntennaPositions(fixes, LEVERS)


def _sample(tr, k: int) -> ImuSample:
    a, v = tr.dtheta[k], tr.dvel[k]
    return ImuSample(t=float(tr.t[k]), dt=0.01, dtheta=tuple(a), dvel=tuple(v))  # type: ignore[arg-type]


def test_delayed_measurement_equals_timely_one() -> None:
    tr, mk = _setup()
    timely, late = mk(), mk()
    delay = 25  # samples = 250 ms
    meas_k = list(range(50, 1800, 50))  # every 0.5 s
    queue: list[tuple[int, float]] = []
    for k in range(len(tr.t)):
        s = _sample(tr, k)
        timely.propagate(s)
        late.propagate(s)
        if k in meas_k:
            t = float(tr.t[k])
            r = timely.update(t, _fixes(tr, t))
            assert r.applied and len(r.accepted) == 6
            queue.append((k + delay, t))
        while queue and queue[0][0] == k:
            _, t = queue.pop(0)
            r = late.update(t, _fixes(tr, t))
            assert r.applied and not r.too_old
    # both converge on the truth and on each other
    pT, _ = tr.imu_pose(np.array([tr.t[-1]]))
    pa = tr.frame.geodetic_to_F(timely.sd.lat, timely.sd.lon, timely.sd.h)
    pb = tr.frame.geodetic_to_F(late.sd.lat, late.sd.lon, late.sd.h)
    assert np.max(np.abs(pa - pT[0])) < 0.003
    assert np.max(np.abs(pb - pT[0])) < 0.003
    assert np.max(np.abs(pa - pb)) < 0.001
    qa, qb = timely.quat_ni, late.quat_ni
    assert 2 * math.degrees(math.acos(min(1.0, abs(float(qa @ qb))))) < 0.005


def test_measurement_older_than_history_is_refused() -> None:
    tr, mk = _setup(3.0)
    f = mk()
    for k in range(len(tr.t)):
        f.propagate(_sample(tr, k))
    r = f.update(float(tr.t[-1]) - 2.0, _fixes(tr, float(tr.t[-1]) - 2.0))
    assert r.too_old and not r.applied


def test_outlier_antenna_rejected_and_counted_others_used() -> None:
    tr, mk = _setup(5.0)
    f = mk()
    n_rej = 0
    for k in range(len(tr.t)):
        f.propagate(_sample(tr, k))
        if k % 10 == 0 and k > 0:
            t = float(tr.t[k])
            r = f.update(t, _fixes(tr, t, outlier="a3" if k > 200 else None))
            if k > 250:
                assert "a3" in r.rejected and len(r.accepted) == 5
                n_rej += 1
    assert f.gate_rejections["a3"] >= n_rej > 0
    assert all(v == 0 for n, v in f.gate_rejections.items() if n != "a3")


def test_point_position_model_pulls_towards_measurement() -> None:
    tr, mk = _setup(1.0)
    f = mk()
    for k in range(50):
        f.propagate(_sample(tr, k))
    t = float(tr.t[49])
    p = tr.point_F(np.array([t]), np.zeros(3))[0]
    lever_i = -np.zeros(3)
    _, Ci = tr.imu_pose(np.array([t]))
    r = f.update(
        t,
        PointPosition(
            lever_i, tr.frame.F_to_ecef(tr.imu_pose(np.array([t]))[0][0]), np.eye(3) * 1e-6
        ),
    )
    assert r.applied
    _ = (p, Ci)
    pa = tr.frame.geodetic_to_F(f.sd.lat, f.sd.lon, f.sd.h)
    assert np.max(np.abs(pa - tr.imu_pose(np.array([t]))[0][0])) < 0.003


def test_block_nis_is_the_solve_of_each_block() -> None:
    """The closed-form 1- to 3-row NIS against ``np.linalg.solve`` on each block; inf where
    a block is not positive definite, NaN for a longer block (``_block_nis`` solves those)."""
    rng = np.random.default_rng(31)
    bounds = np.array([[0, 1], [1, 3], [3, 6], [6, 10], [10, 13]], dtype=np.int64)
    for _ in range(50):
        A = rng.normal(size=(13, 13)) * rng.uniform(1e-3, 1.0, 13)
        S = A @ A.T + np.diag(rng.uniform(1e-6, 1e-3, 13))
        z = rng.normal(scale=0.01, size=13)
        got = block_nis(S, z, bounds)
        for k, (i0, i1) in enumerate(bounds):
            if i1 - i0 > 3:
                assert math.isnan(got[k])
            else:
                zb = z[i0:i1]
                want = float(zb @ np.linalg.solve(S[i0:i1, i0:i1], zb))
                assert got[k] == pytest.approx(want, rel=1e-9)
    z3 = np.array([0.1, -0.2, 0.3])
    one = np.array([[0, 1]], dtype=np.int64)
    two = np.array([[0, 2]], dtype=np.int64)
    three = np.array([[0, 3]], dtype=np.int64)
    assert block_nis(np.array([[-1.0]]), z3[:1], one)[0] == math.inf
    assert block_nis(np.array([[1.0, 2.0], [2.0, 1.0]]), z3[:2], two)[0] == math.inf  # det < 0
    assert block_nis(-np.eye(2), z3[:2], two)[0] == math.inf  # det > 0, negative definite
    for d in ([-1.0, -1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0]):  # det > 0, indefinite
        assert block_nis(np.diag(d), z3, three)[0] == math.inf, d


class _OffsetPoint:
    """A point position whose east row also sees the first augmented state (an offset)."""

    name = "point"

    def __init__(self, inner: PointPosition, n_states: int) -> None:
        self.inner, self.n = inner, n_states

    def evaluate(self, state):  # type: ignore[no-untyped-def]
        m = self.inner.evaluate(state)
        assert m is not None
        H = np.zeros((3, self.n))
        H[:, : m.H.shape[1]] = m.H
        H[0, 15] = 1.0
        return type(m)(z=m.z, H=H, R=m.R, blocks=m.blocks)


def _offset_filters():  # type: ignore[no-untyped-def]
    tr, _ = _setup(2.0)
    p0, C0 = tr.imu_pose(np.array([0.0]))
    lat, lon, h = tr.frame.F_to_geodetic(p0[0])
    q = quat_from_mat(tr.frame.mat_Fn(lat, lon).T @ C0[0])
    spec = ImuErrorSpec()
    P0 = initial_covariance(spec, (0.01,) * 3, 0.05, 0.05, lat, h)
    out = []
    for consider in (False, True):
        cfg = InsFilterConfig(
            spec=spec, aug_tau_s=(1e12,), aug_sigma=(0.005,), aug_consider=(consider,)
        )
        out.append(InsFilter(cfg, 0.0, lat, lon, h, (0, 0, 0), q, P0))
    return tr, out


def test_a_consider_state_is_never_corrected_and_keeps_its_variance() -> None:
    """Schmidt: for one update the estimated states get the optimal filter's gain and
    covariance; the consider state's value and variance stay; over many updates its
    uncertainty keeps the position's sigma from shrinking below it."""
    tr, (est, con) = _offset_filters()
    for k in range(100):
        for f in (est, con):
            f.propagate(_sample(tr, k))
        if k % 10 == 9:
            t = float(tr.t[k])
            pos = tr.frame.F_to_ecef(tr.imu_pose(np.array([t]))[0][0]) + 0.003
            for f in (est, con):
                P_before = f.P.copy()
                r = f.update(t, _OffsetPoint(PointPosition(np.zeros(3), pos, np.eye(3) * 1e-6), 16))
                assert r.applied
            if k == 9:  # the first update from the same prior: the same estimated block
                np.testing.assert_allclose(con.P[:15, :15], est.P[:15, :15], rtol=1e-9, atol=1e-18)
            assert con.P[15, 15] == pytest.approx(P_before[15, 15], rel=1e-9)
    assert con.aug_x[0] == 0.0 and est.aug_x[0] != 0.0
    # the consider state's 5 mm shares the east row: the east position keeps it in its
    # sigma, the north (no offset) is known to the measurements' 1 mm
    assert math.sqrt(con.P[7, 7]) * 6.4e6 > 0.004
    assert math.sqrt(con.P[6, 6]) * 6.4e6 < 0.001


def test_scaling_a_consider_state_keeps_its_correlations() -> None:
    _, (_, con) = _offset_filters()
    P = con.P.copy()
    P[15, 6] = P[6, 15] = 0.5 * math.sqrt(P[15, 15] * P[6, 6])
    con.P = P
    con.scale_aug(0, 0.001)
    assert math.sqrt(con.P[15, 15]) == pytest.approx(0.001)
    rho = con.P[15, 6] / math.sqrt(con.P[15, 15] * con.P[6, 6])
    assert rho == pytest.approx(0.5)
    assert np.all(np.linalg.eigvalsh(con.P) > -1e-18)
