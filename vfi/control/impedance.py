"""Cartesian impedance control law (Zhang et al., eq. 7), as a pure function.

The closed loop is meant to behave as
    Lambda(q) dv + Gamma(q, dq) v = K (x_d - x) - D v + F_ext           (eq. 7)
which the torque
    tau = J^T (K e - D v) + C(q, dq) dq + g(q) + N^T tau_null
renders without force feedback (Villani & De Schutter, Springer Handbook of
Robotics, ch. 9, "impedance control"). The orientation error is the rotation
vector of R_d R^T, the singularity-free form of eq. 7's Euler-angle error with
A(phi) absorbed. Damping is scaled by the task-space inertia
Lambda = (J M^-1 J^T)^-1 (D = Lambda^1/2 2 zeta K^1/2 + transpose, halved):
a plain D = 2 sqrt(K) diverged in rotation (docs/cell.md).

Two rates: :func:`impedance_terms` evaluates what changes slowly with the
configuration (J, M, h, Lambda, D, the null-space projector, the tool pose)
at the control rate; :func:`held_impedance_torque` closes the loop at the
simulation rate on the measured q, dq, with the pose error carried from the
terms' configuration by the held Jacobian (x = x_0 + J (q - q_0), to first
order). :func:`cartesian_impedance_torque` is the law with every term
evaluated at q.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.linalg import _umath_linalg

from vfi.geometry import R_to_rotvec

# The LAPACK kernels np.linalg.inv / eigh call, without their wrappers'
# checks and error-state context (over half their cost on a 7x7, and the law
# runs at the simulation rate); the same results bit for bit. The matrices
# here are symmetric positive definite by construction.
_inv = functools.partial(_umath_linalg.inv, signature="d->d")
_eigh = functools.partial(_umath_linalg.eigh_lo, signature="d->dd")

_REG6 = 1e-6 * np.eye(6)
"""Regulariser of the task-space inertia's inverse (near singular poses)."""


@functools.cache
def _eye(n: int) -> np.ndarray:
    """np.eye(n), built once (never mutated)."""
    return np.eye(n)


def _sqrtm_spd(A: np.ndarray) -> np.ndarray:
    w, V = _eigh(0.5 * (A + A.T))
    return (V * np.sqrt(np.maximum(w, 0.0))) @ V.T


def stiffness_sqrt(K: np.ndarray) -> np.ndarray:
    """K^1/2 of a diagonal (6) or symmetric (6x6) stiffness, as the damping uses it."""
    return _sqrtm_spd(np.diag(K) if np.ndim(K) == 1 else np.asarray(K))


def pose_error_twist(X_WT: np.ndarray, X_WD: np.ndarray) -> np.ndarray:
    """6-D error [p_d - p; rotvec(R_d R^T)] in world axes."""
    e = np.empty(6)
    e[:3] = X_WD[:3, 3] - X_WT[:3, 3]
    e[3:] = R_to_rotvec(X_WD[:3, :3] @ X_WT[:3, :3].T)
    return e


@dataclass(frozen=True)
class ImpedanceTerms:
    """The slowly varying terms of eq. 7 at one configuration q_0."""

    q: np.ndarray
    """q_0, the arm joints (n)."""
    J: np.ndarray
    """Tool Jacobian at q_0, world axes (6xn)."""
    h: np.ndarray
    """Non-linear effects C(q_0, dq_0) dq_0 + g(q_0) (n)."""
    D: np.ndarray
    """Inertia-scaled damping (6x6)."""
    N: np.ndarray
    """Dynamically consistent null-space projector I - J^T Jbar^T (nxn)."""


def impedance_terms(J: np.ndarray, M: np.ndarray, h: np.ndarray, q: np.ndarray, K_sqrt: np.ndarray,
                    zeta: float = 1.0) -> ImpedanceTerms:
    """Eq. 7's configuration-dependent terms at q (J (6xn), M (nxn), h (n),
    K_sqrt = :func:`stiffness_sqrt` of the stiffness)."""
    Minv = _inv(M)
    Lam = _inv(J @ Minv @ J.T + _REG6)
    Ls = _sqrtm_spd(Lam)
    D = zeta * (Ls @ K_sqrt + K_sqrt @ Ls)
    Jbar = Minv @ J.T @ Lam
    N = _eye(len(q)) - J.T @ Jbar.T
    return ImpedanceTerms(q=np.array(q, float), J=J, h=h, D=D, N=N)


def held_impedance_torque(t: ImpedanceTerms, e_0: np.ndarray, q: np.ndarray, dq: np.ndarray, K: np.ndarray,
                          q_null: np.ndarray, k_null: float = 10.0, tau_max: np.ndarray | None = None,
                          v_d: np.ndarray | None = None) -> np.ndarray:
    """Joint torques of eq. 7 at (q, dq) with the terms ``t`` held from q_0.

    ``e_0`` is the target's pose error against the tool at q_0,
    [p_d - p_0; rotvec(R_d R_0^T)] (:func:`pose_error_twist`); the error at q
    is carried from it by the held Jacobian, e = e_0 - J (q - q_0), first
    order in q - q_0 (a control period's motion). K (6x6) is the stiffness in
    world axes, the rest as :func:`cartesian_impedance_torque`.
    """
    e = e_0 - t.J @ (q - t.q)
    v = t.J @ dq
    dv = v if v_d is None else v - v_d
    tau = t.J.T @ (K @ e - t.D @ dv) + t.h
    d_null = 2.0 * np.sqrt(k_null)
    tau += t.N @ (k_null * (q_null - q) - d_null * dq)
    if tau_max is not None:
        tau = np.minimum(np.maximum(tau, -tau_max), tau_max)  # np.clip, without its wrapper's cost
    return tau


def cartesian_impedance_torque(
    J: np.ndarray,
    M: np.ndarray,
    h: np.ndarray,
    e: np.ndarray,
    dq: np.ndarray,
    K: np.ndarray,
    q: np.ndarray,
    q_null: np.ndarray,
    zeta: float = 1.0,
    k_null: float = 10.0,
    tau_max: np.ndarray | None = None,
    v_d: np.ndarray | None = None,
    K_sqrt: np.ndarray | None = None,
) -> np.ndarray:
    """Joint torques of the Cartesian impedance law (eq. 7).

    J (6xn), M (nxn), h (n) non-linear effects, e (6) pose error, dq (n),
    K (6) diagonal or (6x6) symmetric stiffness [N/m, N m/rad] in world axes
    (a stiffness given in another frame k is R_Wk K R_Wk^T), q/q_null (n) for the
    null-space posture term, tau_max (n) symmetric torque limits. K_sqrt is
    :func:`stiffness_sqrt` of K, for a caller whose stiffness seldom changes.
    Every term is evaluated at q: :func:`held_impedance_torque` with the
    terms of q itself.
    """
    K = np.diag(K) if np.ndim(K) == 1 else np.asarray(K)
    Ks = stiffness_sqrt(K) if K_sqrt is None else K_sqrt
    return held_impedance_torque(impedance_terms(J, M, h, q, Ks, zeta), e, q, dq, K, q_null, k_null, tau_max, v_d)
