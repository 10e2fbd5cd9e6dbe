"""The reusable 15-state error-state SINS filter engine (closed loop, paper §3.2-3.3).

Use it like this (the cabin and the Stewart navigators both do)::

    f = InsFilter(InsFilterConfig(spec=ImuErrorSpec.from_datasheet()),
                  t0, lat, lon, h, vel_n=(0, 0, 0), quat_ni=q, P0=P0)
    for s in imu_samples:                 # ImuSample in the IMU sensor frame i
        f.propagate(s)                    # strapdown at IMU rate (cheap scalar code)
        if have_measurement:
            r = f.update(t_meas, model)   # model.evaluate(NominalState) -> Measurement | None
            r.accepted, r.rejected, r.nis # per block (e.g. per antenna) names and NIS

State: the nominal SINS (``lat``, ``lon``, ``h`` geodetic rad/rad/m, ``vel_n`` ENU m/s,
``quat_ni`` (w, x, y, z) of C_i^n, i = IMU sensor frame), the estimated gyro and accelerometer
biases in i (rad/s, m/s^2), and the 15x15 error covariance ``P`` in the state order of
``fusion.error_model`` (phi ENU, dV ENU, dL dlambda dh, eps xyz, nabla xyz).

* ``propagate(s)``: one strapdown step with the bias-corrected increments (``dt`` from the
  sample; a sample with ``valid=False`` or a non-positive ``dt`` is skipped). The
  error-state transition is accumulated and the covariance is propagated every
  ``cov_interval_s`` (second-order series discretisation on the interval's mean specific force)
  and always before an update; ``flush()`` forces it.
* ``update(t, model)``: ``t`` is the measurement's own time (not its arrival time). If t is
  older than the current state, the model is evaluated on the nominal state at t rebuilt by
  ``fusion.history.NominalHistory`` (within ``history_s``; older: ``UpdateResult.too_old``) and
  H is carried to the current error state. Each block of the measurement is gated on its own
  chi-square at ``gate_probability`` (rejections counted in ``gate_rejections``); the accepted
  blocks are applied together in Joseph form and the error estimate is fed back into the
  nominal state (closed loop), which resets the error state to zero.
* ``reset(...)`` re-initialises the state honestly (counted in ``resets``).
* Augmented states (``aug_tau_s``, ``aug_sigma``): first-order Gauss-Markov error states after
  the 15 (state 15 + j, nominal value ``aug_x[j]``, defined as computed minus true like the
  navigation errors), for example a GNSS antenna's time-correlated error. A measurement model
  that does not know them returns a 15-column H; one that does returns ``n_states`` columns.
  They are propagated in closed form and fed back like the biases (``aug_x -= dx``).

Nothing here reads a clock or does I/O.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from fusion import earth, kalman
from fusion.error_model import (
    N_STATES,
    ImuErrorSpec,
    noise_matrix,
    propagate_augmented,
    propagate_covariance,
)
from fusion.history import NominalHistory
from fusion.jit import kernel
from fusion.measurements import MeasurementModel, NominalState
from fusion.rotation import QuatT, mat_from_quat_scaled_t, quat_rotate_small_t
from fusion.smoother import RtsRecorder
from fusion.strapdown import Strapdown
from fusion.types import ImuSample

Array = NDArray[np.float64]


def _block_nis(S: Array, z: Array, blocks: tuple[tuple[str, int, int], ...]) -> list[float]:
    """NIS of each block on its own (closed form for blocks of 1 to 3 rows)."""
    bounds, longest = _bounds(tuple([(i0, i1) for _, i0, i1 in blocks]))
    out: list[float] = block_nis(S, z, bounds).tolist()
    if longest <= 3:
        return out
    for k, (_, i0, i1) in enumerate(blocks):
        if i1 - i0 > 3:
            zb = z[i0:i1]
            try:
                out[k] = float(zb @ np.linalg.solve(S[i0:i1, i0:i1], zb))
            except np.linalg.LinAlgError:
                out[k] = math.inf
    return out


def _mat(q: QuatT | Array) -> Array:
    """``rotation.mat_from_quat(q)``, the same numbers, without its generator."""
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return np.array(mat_from_quat_scaled_t((w, x, y, z), 2.0 / (w * w + x * x + y * y + z * z)))


def _vec3(v: Array) -> tuple[float, float, float]:
    x, y, z = v.tolist()
    return (x, y, z)


@kernel
def position_sigmas(P: Array, east_m_per_rad: float, north_m_per_rad: float) -> Array:
    """1-sigma E, N, U (m) of the position error states (dL, dlambda, dh) of ``P``."""
    out = np.empty(3)
    out[0] = math.sqrt(max(P[7, 7] * east_m_per_rad**2, 0.0))
    out[1] = math.sqrt(max(P[6, 6] * north_m_per_rad**2, 0.0))
    out[2] = math.sqrt(max(P[8, 8], 0.0))
    return out


@lru_cache(maxsize=64)
def _bounds(rows: tuple[tuple[int, int], ...]) -> tuple[NDArray[np.int64], int]:
    """The blocks' [i0, i1) rows as an array for ``block_nis``, and the longest block's rows
    (a model's rows repeat from one measurement to the next; its block names, e.g. the
    antennas in their order of arrival, need not, and are no part of the key)."""
    bounds = np.array(rows, dtype=np.int64).reshape(-1, 2)
    return bounds, max((i1 - i0 for i0, i1 in rows), default=0)


@kernel
def block_nis(S: Array, z: Array, bounds: NDArray[np.int64]) -> Array:
    """z_b^T S_bb^-1 z_b of the row blocks [i0, i1) in ``bounds`` of one to three rows; inf
    where the block is not positive definite (its NIS would mean nothing, and a negative
    one would pass the gate); NaN for longer blocks."""
    out = np.empty(bounds.shape[0])
    for k in range(bounds.shape[0]):
        i, m = bounds[k, 0], bounds[k, 1] - bounds[k, 0]
        if m == 1:
            s = S[i, i]
            out[k] = z[i] * z[i] / s if s > 0.0 else math.inf
        elif m == 2:
            a, b, d = S[i, i], S[i, i + 1], S[i + 1, i + 1]
            det = a * d - b * b
            if det <= 0.0 or a <= 0.0:  # Sylvester: not positive definite
                out[k] = math.inf
            else:
                x, y = z[i], z[i + 1]
                out[k] = (d * x * x - 2.0 * b * x * y + a * y * y) / det
        elif m == 3:
            a, b, c = S[i, i], S[i, i + 1], S[i, i + 2]
            d, e, f = S[i + 1, i + 1], S[i + 1, i + 2], S[i + 2, i + 2]
            # inverse of the symmetric [[a b c] [b d e] [c e f]] by cofactors
            A = d * f - e * e
            B = c * e - b * f
            C = b * e - c * d
            det = a * A + b * B + c * C
            G = a * d - b * b
            if det <= 0.0 or a <= 0.0 or G <= 0.0:  # Sylvester: not positive definite
                out[k] = math.inf
            else:
                D = a * f - c * c
                E = b * c - a * e
                x, y, w = z[i], z[i + 1], z[i + 2]
                q = A * x * x + D * y * y + G * w * w + 2.0 * (B * x * y + C * x * w + E * y * w)
                out[k] = q / det
        else:
            out[k] = math.nan
    return out


@dataclass(frozen=True, slots=True)
class InsFilterConfig:
    spec: ImuErrorSpec = field(default_factory=ImuErrorSpec)
    gate_probability: float = 0.9999
    cov_interval_s: float = 0.05
    history_s: float = 0.5
    max_dt_s: float = 0.1
    # first-order Gauss-Markov states appended after the 15 (e.g. each GNSS antenna's
    # time-correlated error): correlation time and steady 1-sigma of each
    aug_tau_s: tuple[float, ...] = ()
    aug_sigma: tuple[float, ...] = ()
    # which of them are consider (Schmidt) states: carried in the covariance, with their
    # correlations, but never corrected (their row of the gain is zero; the Joseph form
    # keeps the posterior right for that gain): an error whose value is known from
    # elsewhere and whose uncertainty must still reach the other states' sigmas
    aug_consider: tuple[bool, ...] = ()


@dataclass(frozen=True)
class FilterStart:
    """The initial nominal state (IMU sensor frame i in n), error covariance and biases (in i)
    of a filter."""

    lat: float
    lon: float
    h: float
    vel_n: tuple[float, float, float] | Array
    quat_ni: tuple[float, float, float, float] | Array
    P0: Array
    gyro_bias: Array | None = None
    accel_bias: Array | None = None


@dataclass(frozen=True, slots=True)
class UpdateResult:
    """What one ``update`` did. ``nis`` maps block name to its NIS (accepted and rejected)."""

    applied: bool
    accepted: tuple[str, ...] = ()
    rejected: tuple[str, ...] = ()
    nis: dict[str, float] = field(default_factory=dict)
    dof: int = 0
    nis_total: float = 0.0
    too_old: bool = False
    dx: Array | None = None
    s_diag: Array | None = None  # the innovation variance of every row, before the gate


class InsFilter:
    """Nominal SINS state + 15x15 error covariance with closed-loop corrections."""

    def __init__(
        self,
        cfg: InsFilterConfig,
        t: float,
        lat: float,
        lon: float,
        h: float,
        vel_n: tuple[float, float, float] | Array,
        quat_ni: tuple[float, float, float, float] | Array,
        P0: Array,
        gyro_bias: Array | None = None,
        accel_bias: Array | None = None,
    ) -> None:
        self.cfg = cfg
        self.spec = cfg.spec
        self._Qc = noise_matrix(cfg.spec)
        self._decay = (-1.0 / cfg.spec.gyro_bias_tau, -1.0 / cfg.spec.accel_bias_tau)
        self.history = NominalHistory(cfg.history_s)
        self._keep_history = cfg.history_s > 0.0
        self._max_dt = cfg.max_dt_s
        self._cov_int = cfg.cov_interval_s
        if len(cfg.aug_tau_s) != len(cfg.aug_sigma):
            raise ValueError("aug_tau_s and aug_sigma differ in length")
        self.n_aug = len(cfg.aug_tau_s)
        self.n_states = N_STATES + self.n_aug
        self._gain_mask: Array | None = None  # zero on the consider states (aug_consider)
        if any(cfg.aug_consider):
            if len(cfg.aug_consider) != self.n_aug:
                raise ValueError("aug_consider and aug_tau_s differ in length")
            mask = np.ones(self.n_states)
            mask[N_STATES:] = [0.0 if c else 1.0 for c in cfg.aug_consider]
            self._gain_mask = mask
        self._aug_rate = -1.0 / np.asarray(cfg.aug_tau_s, dtype=float)
        self._aug_var = np.square(np.asarray(cfg.aug_sigma, dtype=float))
        # exp(-T / tau) and the variance it adds over the last interval T (see flush)
        self._aug_T = math.nan
        self._aug_g: tuple[Array, Array] = (self._aug_var, self._aug_var)
        self.recorder: RtsRecorder | None = None
        self.gate_rejections: dict[str, int] = defaultdict(int)
        self.resets = 0
        self._init(t, FilterStart(lat, lon, h, vel_n, quat_ni, P0, gyro_bias, accel_bias))

    def _init(self, t: float, st: FilterStart) -> None:
        vel_n, P0, gyro_bias, accel_bias = st.vel_n, st.P0, st.gyro_bias, st.accel_bias
        v = (float(vel_n[0]), float(vel_n[1]), float(vel_n[2]))
        q = tuple(float(c) for c in st.quat_ni)
        n = math.sqrt(sum(c * c for c in q))
        self.sd = Strapdown(t, st.lat, st.lon, st.h, v, (q[0] / n, q[1] / n, q[2] / n, q[3] / n))
        P = np.array(P0, dtype=float)
        if self.n_aug and P.shape[0] == N_STATES:
            # augmented states start at their steady variance, uncorrelated with the rest
            Pa = np.zeros((self.n_states, self.n_states))
            Pa[:N_STATES, :N_STATES] = P
            Pa[N_STATES:, N_STATES:] = np.diag(self._aug_var)
            P = Pa
        if P.shape != (self.n_states, self.n_states):
            raise ValueError(f"P0 must be {self.n_states}x{self.n_states}")
        self.P: Array = P
        # the augmented states' nominal values (closed loop, like the biases)
        self.aug_x: Array = np.zeros(self.n_aug)
        self.gyro_bias: Array = np.zeros(3) if gyro_bias is None else np.array(gyro_bias, float)
        self.accel_bias: Array = np.zeros(3) if accel_bias is None else np.array(accel_bias, float)
        self._bg = _vec3(self.gyro_bias)
        self._ba = _vec3(self.accel_bias)
        self._acc_dt = 0.0
        self._acc_f = [0.0, 0.0, 0.0]
        self._last_dth: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._last_dt = 1.0
        self.F_last: Array = np.zeros((self.n_states, self.n_states))
        if self.n_aug:
            self.F_last[N_STATES:, N_STATES:] = np.diag(self._aug_rate)
        self.p_version = getattr(self, "p_version", 0) + 1
        self.history.clear()
        self._push_history()

    # -- state access (the nominal scalars, position included, are ``sd``'s) -------------
    @property
    def t(self) -> float:
        return self.sd.t

    @property
    def vel_n(self) -> Array:
        return np.array([self.sd.ve, self.sd.vn, self.sd.vu])

    @property
    def quat_ni(self) -> Array:
        return np.array(self.sd.q)

    @property
    def mat_ni(self) -> Array:
        return _mat(self.sd.q)

    @property
    def omega_Ii_i(self) -> Array:
        return np.array(self.omega_Ii_t)

    @property
    def omega_Ii_t(self) -> tuple[float, float, float]:
        """The latest bias-corrected angular rate in i, rad/s, as a tuple."""
        d, dt = self._last_dth, self._last_dt
        return (d[0] / dt, d[1] / dt, d[2] / dt)

    def state(self) -> NominalState:
        """The nominal state now."""
        sd = self.sd
        return self._nominal(sd.t, sd.lat, sd.lon, sd.h, (sd.ve, sd.vn, sd.vu), sd.q)

    def _nominal(
        self, t: float, lat: float, lon: float, h: float, vel_n: tuple[float, ...], q: QuatT
    ) -> NominalState:
        """A nominal state of these position, velocity and attitude with the biases and the
        angular rate now."""
        return NominalState(
            t,
            lat,
            lon,
            h,
            np.array(vel_n),
            np.array(q),
            _mat(q),
            self.gyro_bias.copy(),
            self.accel_bias.copy(),
            np.array(self.omega_Ii_t),
        )

    def state_at(self, t: float) -> NominalState | None:
        """The nominal state at a past time ``t`` (within the history), corrections included."""
        sd = self.sd
        if t >= sd.t - 1e-9:
            dt = t - sd.t
            if dt > self.cfg.max_dt_s:
                return None
            if dt <= 0.0:
                return self.state()
            # short extrapolation with the current velocity
            rm, rn = earth.radii(sd.lat)
            lat = sd.lat + sd.vn * dt / (rm + sd.h)
            lon = sd.lon + sd.ve * dt / ((rn + sd.h) * math.cos(sd.lat))
            return self._nominal(t, lat, lon, sd.h + sd.vu * dt, (sd.ve, sd.vn, sd.vu), sd.q)
        e = self.history.lookup(t)
        if e is None:
            return None
        return self._nominal(t, e[1], e[2], e[3], e[4:7], (e[7], e[8], e[9], e[10]))

    # -- propagation --------------------------------------------------------------------
    def propagate(self, s: ImuSample) -> None:
        dt = s.dt
        if not s.valid or not (0.0 < dt <= self._max_dt):
            return
        dth, f, entry = self.sd.advance(s.t, s.dtheta, s.dvel, self._bg, self._ba, dt)
        acc = self._acc_f
        acc[0] += f[0]
        acc[1] += f[1]
        acc[2] += f[2]
        self._acc_dt += dt
        self._last_dth = dth
        self._last_dt = dt
        if self._keep_history:
            self.history.push(entry)
        if self._acc_dt >= self._cov_int:
            self.flush()

    def restart_history(self) -> None:
        """Forget the nominal history: it starts again at the current state (after the
        state was moved by hand, e.g. carried over an IMU gap)."""
        self.history.clear()
        self._push_history()

    def _push_history(self) -> None:
        sd = self.sd
        q = sd.q
        self.history.push((sd.t, sd.lat, sd.lon, sd.h, sd.ve, sd.vn, sd.vu, q[0], q[1], q[2], q[3]))

    def flush(self) -> None:
        """Propagate the covariance over the interval accumulated since the last call."""
        T = self._acc_dt
        if T <= 0.0:
            return
        sd = self.sd
        a = self._acc_f
        rm, rn = earth.radii(sd.lat)
        rec = self.recorder
        if rec is not None:
            rec.close(self.P)
        m = self.n_aug
        P = self.P
        # system_matrix, discretize_series and kalman.predict in one compiled call
        Pc, F, Phi = propagate_covariance(
            np.ascontiguousarray(P[:N_STATES, :N_STATES]) if m else P,
            sd.lat,
            rm + sd.h,
            rn + sd.h,
            earth.gravity(sd.lat, sd.h),
            (sd.ve, sd.vn, sd.vu),
            (a[0] / T, a[1] / T, a[2] / T),
            _mat(sd.q),
            self._decay,
            self._Qc,
            T,
        )
        if m:
            # the Gauss-Markov states are uncoupled: P's other blocks are propagated in closed
            # form (exact), at O(15^2 m + m^2) instead of O((15 + m)^3)
            if self._aug_T != T:  # (the interval is the same time after time)
                g = np.exp(self._aug_rate * T)
                self._aug_T, self._aug_g = T, (g, self._aug_var * (1.0 - g * g))
            g, q = self._aug_g
            Pn = propagate_augmented(P, Pc, Phi, g, q)
            self.P = Pn
            self.aug_x = self.aug_x * g
            self.F_last[:N_STATES, :N_STATES] = F
            if rec is not None:
                Phi_n = np.zeros_like(Pn)
                Phi_n[:N_STATES, :N_STATES] = Phi
                Phi_n[N_STATES:, N_STATES:] = np.diag(g)
                rec.epoch(sd.t, self._state_tuple(), self.P, Phi_n)
        else:
            self.P = Pc
            self.F_last = F
            if rec is not None:
                rec.epoch(sd.t, self._state_tuple(), self.P, Phi)
        self.p_version += 1
        self._acc_dt = 0.0
        self._acc_f = [0.0, 0.0, 0.0]

    # -- update ------------------------------------------------------------------------
    def update(self, t: float, model: MeasurementModel) -> UpdateResult:
        """Apply a measurement of time ``t`` (see the module docstring)."""
        self.flush()
        st = self.state_at(t)
        if st is None:
            return UpdateResult(applied=False, too_old=True)
        meas = model.evaluate(st)
        if meas is None:
            return UpdateResult(applied=False)
        z, R, P = meas.z, meas.R, self.P
        H = meas.H
        if H.shape[1] < self.n_states:  # a model of the 15 core states only
            Hn = np.zeros((H.shape[0], self.n_states))
            Hn[:, : H.shape[1]] = H
            H = Hn
        H, PHt, S, finite = kalman.innovation(P, H, R, z, self.F_last, self.sd.t - t)
        if not finite:
            return UpdateResult(applied=False)
        blocks = meas.block_list()
        nis_vals = _block_nis(S, z, blocks)
        s_diag = np.diag(S).copy()
        keep: list[int] = []
        acc_names: list[str] = []
        rej_names: list[str] = []
        nis_map: dict[str, float] = {}
        prob = self.cfg.gate_probability
        for (name, i0, i1), nb in zip(blocks, nis_vals, strict=True):
            nis_map[name] = nb
            if nb <= kalman.chi2_threshold(prob, i1 - i0):
                keep.extend(range(i0, i1))
                acc_names.append(name)
            else:
                rej_names.append(name)
                self.gate_rejections[name] += 1
        if not keep:
            return UpdateResult(
                applied=False,
                rejected=tuple(rej_names),
                nis=nis_map,
                dof=0,
                nis_total=0.0,
                s_diag=s_diag,
            )
        if len(keep) < len(z):
            idx = np.array(keep)
            z, H, R = z[idx], H[idx], R[np.ix_(idx, idx)]
            PHt = np.ascontiguousarray(PHt[:, idx])
            S = S[np.ix_(idx, idx)]
        K_rows = PHt if self._gain_mask is None else PHt * self._gain_mask[:, None]
        dx, self.P, nis_total = kalman.joseph(P, K_rows, S, H, R, z)
        self.p_version += 1
        self._feedback(dx)
        if self.recorder is not None:
            self.recorder.correction(dx)
        return UpdateResult(
            applied=True,
            accepted=tuple(acc_names),
            rejected=tuple(rej_names),
            nis=nis_map,
            dof=len(z),
            nis_total=nis_total,
            dx=dx,
            s_diag=s_diag,
        )

    def _feedback(self, dx: Array) -> None:
        """Closed-loop correction: fold the error estimate into the nominal state."""
        sd = self.sd
        px, py, pz, dve, dvn, dvu, dlat, dlon, dh = dx[0:9].tolist()
        sd.q = quat_rotate_small_t((px, py, pz), sd.q)
        sd.ve -= dve
        sd.vn -= dvn
        sd.vu -= dvu
        sd.lat -= dlat
        sd.lon -= dlon
        sd.h -= dh
        self.gyro_bias = self.gyro_bias + dx[9:12]
        self.accel_bias = self.accel_bias + dx[12:15]
        self._bg = _vec3(self.gyro_bias)
        self._ba = _vec3(self.accel_bias)
        if self.n_aug:
            self.aug_x = self.aug_x - dx[N_STATES:]
        self.history.push_correction((sd.t, px, py, pz, dve, dvn, dvu, dlat, dlon, dh))

    # -- smoothing -----------------------------------------------------------------------
    def _state_tuple(self) -> tuple[float, ...]:
        sd = self.sd
        return (sd.lat, sd.lon, sd.h, sd.ve, sd.vn, sd.vu, *sd.q, *self._bg, *self._ba)

    def attach_recorder(self, rec: RtsRecorder) -> None:
        """Record from now on for ``fusion.smoother.rts_smooth`` (the current state opens it)."""
        self.flush()
        self.recorder = rec
        rec.epoch(self.sd.t, self._state_tuple(), self.P, np.eye(self.n_states))

    # -- misc ----------------------------------------------------------------------------
    def reset(self, t: float, st: FilterStart) -> None:
        """Start again from ``st`` at ``t`` (the gate's rejection counts kept)."""
        self.resets += 1
        self.recorder = None  # a smoothing segment ends at a reset
        self._init(t, st)

    def reset_aug(self, idx: slice) -> None:
        """Augmented states ``idx`` (0 = the first after the 15) back to their prior: zero
        nominal value, steady variance, no correlation with the rest."""
        j = np.arange(self.n_aug)[idx] + N_STATES
        P = self.P.copy()
        P[j, :] = 0.0
        P[:, j] = 0.0
        P[j, j] = self._aug_var[j - N_STATES]
        self.P = P
        self.aug_x = self.aug_x.copy()
        self.aug_x[j - N_STATES] = 0.0
        self.p_version += 1

    def scale_aug(self, j: int, sigma: float) -> None:
        """Augmented state ``j`` (0 = the first after the 15) rescaled to the 1-sigma
        ``sigma``, its correlations with the rest kept (P -> D P D, D = 1 but at j): a
        consider state whose value is known better, or worse, than before."""
        k = N_STATES + j
        v = float(self.P[k, k])
        if not (v > 0.0 and math.isfinite(sigma)) or sigma <= 0.0:
            return
        c = sigma / math.sqrt(v)
        P = self.P.copy()
        P[k, :] *= c
        P[:, k] *= c
        self.P = P
        self.p_version += 1

    def sigma_att(self) -> Array:
        """1-sigma misalignment about E, N, U (rad)."""
        return np.sqrt(np.maximum(np.diag(self.P)[0:3], 0.0))

    def sigma_vel_mps(self) -> Array:
        """1-sigma velocity error E, N, U (m/s)."""
        return np.sqrt(np.maximum(np.diag(self.P)[3:6], 0.0))

    def sigma_pos_m(self) -> Array:
        """1-sigma position error E, N, U (m)."""
        sd = self.sd
        rm, rn = earth.radii(sd.lat)
        return position_sigmas(self.P, (rn + sd.h) * math.cos(sd.lat), rm + sd.h)
