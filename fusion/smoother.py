"""Rauch-Tung-Striebel smoother for the closed-loop error-state filter (replays, post-processing).

Attach an ``RtsRecorder`` to an ``InsFilter`` (``filt.recorder = RtsRecorder()``) before the
run; the filter then records, at each covariance epoch k, the nominal state just after the
prediction x⁻_k, the prior P⁻_k, the transition Φ_{k-1,k}, the sum of the error estimates
dx_k fed back at that epoch and the posterior P⁺_k. ``rts_smooth`` runs the backward pass on
the error state: with D_k the smoothed error of x⁻_k (x⁻_k - truth) and D⁺_k that of the
filtered x⁺_k = x⁻_k ⊖ dx_k,

    D⁺_k = A_k D_{k+1},   A_k = P⁺_k Φ_{k,k+1}ᵀ (P⁻_{k+1})⁻¹,   D_k = dx_k + D⁺_k,
    P^s_k = P⁺_k + A_k (P^s_{k+1} - P⁻_{k+1}) A_kᵀ,

and returns x⁻_k ⊖ D_k at every epoch (D⁺ = 0 at the last one, where smoothed = filtered).
Memory is three n x n matrices per epoch (n = 15: about 5 kB, 20 Hz epochs 6 MB per minute;
the cabin with six antennas' Gauss-Markov states, n = 33: about 26 kB).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusion.measurements import InsState

Array = NDArray[np.float64]
# (lat, lon, h, ve, vn, vu, qw, qx, qy, qz, bgx, bgy, bgz, bax, bay, baz)
StateT = tuple[float, ...]


@dataclass
class RtsRecorder:
    t: list[float] = field(default_factory=list)
    x_prior: list[StateT] = field(default_factory=list)
    P_prior: list[Array] = field(default_factory=list)
    Phi: list[Array] = field(default_factory=list)  # Phi[k]: from epoch k-1 to k (Phi[0] = I)
    dx: list[Array] = field(default_factory=list)
    P_post: list[Array] = field(default_factory=list)

    def epoch(self, t: float, x_prior: StateT, P_prior: Array, Phi: Array) -> None:
        """A new covariance epoch (the previous one's posterior is the current P)."""
        if len(self.P_post) < len(self.t) and self.t:
            raise RuntimeError("close the previous epoch first")
        self.t.append(t)
        self.x_prior.append(x_prior)
        self.P_prior.append(P_prior.copy())
        self.Phi.append(Phi.copy())
        self.dx.append(np.zeros(P_prior.shape[0]))

    def correction(self, dx: Array) -> None:
        if self.dx:
            self.dx[-1] = self.dx[-1] + dx

    def close(self, P_post: Array) -> None:
        """The posterior of the newest epoch (called before the next prediction)."""
        if len(self.P_post) < len(self.t):
            self.P_post.append(P_post.copy())

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True, slots=True)
class SmoothedState(InsState):
    """A smoothed epoch: the state, the biases and the smoothed error covariance ``P``."""

    gyro_bias: Array
    accel_bias: Array
    P: Array


def apply_error(x: StateT, d: Array) -> StateT:
    """x ⊖ d: remove the error d (error-state convention of fusion.error_model) from x."""
    lat, lon, h, ve, vn, vu, qw, qx, qy, qz = x[:10]
    px, py, pz = 0.5 * float(d[0]), 0.5 * float(d[1]), 0.5 * float(d[2])
    nw = qw - px * qx - py * qy - pz * qz
    nx = qx + px * qw + py * qz - pz * qy
    ny = qy - px * qz + py * qw + pz * qx
    nz = qz + px * qy - py * qx + pz * qw
    inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return (
        lat - float(d[6]),
        lon - float(d[7]),
        h - float(d[8]),
        ve - float(d[3]),
        vn - float(d[4]),
        vu - float(d[5]),
        nw * inv,
        nx * inv,
        ny * inv,
        nz * inv,
        *(x[10 + i] + float(d[9 + i]) for i in range(6)),
    )


def rts_smooth(rec: RtsRecorder, P_last: Array | None = None) -> list[SmoothedState]:
    """Backward pass over a recording; ``P_last`` closes the newest epoch if still open."""
    n = len(rec)
    if n == 0:
        return []
    if len(rec.P_post) < n:
        if P_last is None:
            raise ValueError("the newest epoch has no posterior: pass P_last")
        rec.close(P_last)
    out: list[SmoothedState] = [None] * n  # type: ignore[list-item]
    D_post = np.zeros(rec.P_post[-1].shape[0])
    D_next = np.zeros_like(D_post)
    Ps = rec.P_post[-1]
    for k in range(n - 1, -1, -1):
        if k < n - 1:
            Pp = rec.P_prior[k + 1]
            d = np.sqrt(np.maximum(np.diag(Pp), 1e-300))
            # A = P+ Phi^T (P-)^-1, solved on the scaled prior for conditioning
            PpS = Pp / np.outer(d, d)
            B = (rec.Phi[k + 1] @ rec.P_post[k]) / d[:, None]
            A = np.linalg.solve(PpS, B).T / d[None, :]
            D_post = A @ D_next
            Ps = rec.P_post[k] + A @ (Ps - Pp) @ A.T
            Ps = 0.5 * (Ps + Ps.T)
        D = rec.dx[k] + D_post
        x = apply_error(rec.x_prior[k], D)
        out[k] = SmoothedState(
            t=rec.t[k],
            lat=x[0],
            lon=x[1],
            h=x[2],
            vel_n=np.array(x[3:6]),
            quat_ni=np.array(x[6:10]),
            gyro_bias=np.array(x[10:13]),
            accel_bias=np.array(x[13:16]),
            P=Ps.copy(),
        )
        D_next = D
    return out
