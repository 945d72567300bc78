"""Elementwise kernels behind the physics' array API, and the steady state of a moving piston.

The array-level functions of :mod:`~ehagym.physics.eha`, :mod:`~ehagym.physics.arm` and
:mod:`~ehagym.physics.coupled` broadcast their inputs and call these loops; :func:`flow_balance`
gives the flow-balanced chamber pressures of a piston moving at a given rate.

Inputs are flat, equally long float64 arrays (the callers broadcast and ravel); ``P`` is one packed
parameter vector (:func:`ehagym.physics.params.pack` for an actuator,
:func:`ehagym.physics.arm.pack_arm_body` for the arm). Each loop calls the scalar kernels of
:mod:`ehagym.physics.eha_kernels` and :mod:`ehagym.physics.arm_kernels` (inlined into it,
:mod:`ehagym.physics.jit`): no arithmetic of its own, so the array API gives the numbers the
stepping kernels compute.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ehagym.physics.arm_equations import (
    J_EA,
    J_EB,
    J_EOFF,
    J_SA,
    J_SB,
    J_SOFF,
    _arm_bias,
    _arm_gravity,
    _arm_mass,
    _mount,
    _solve2,
    _tip_jac,
    _tip_torque,
)
from ehagym.physics.eha_kernels import (
    I_AA,
    I_AB,
    I_CTL,
    I_DPCR,
    I_KQ,
    I_PR,
    I_PS,
    _beta,
    _cyl,
    _eha_f,
    _hyd,
    _rsqrt,
    _spool,
    _stop,
    _valve,
    _volumes,
)
from ehagym.physics.jit import njit

__all__ = [
    "flow_balance",
    "v_arm_accel",
    "v_arm_bias",
    "v_arm_gravity",
    "v_arm_mass",
    "v_beta",
    "v_cyl",
    "v_eha_rhs",
    "v_flow_balance",
    "v_mount",
    "v_pressure_rates",
    "v_rsqrt",
    "v_spool",
    "v_stop",
    "v_tip_jac",
    "v_tip_torque",
    "v_valve",
    "v_volumes",
]


@njit()
def v_rsqrt(dp: NDArray[np.float64], dp_cr: float) -> NDArray[np.float64]:
    """:func:`_rsqrt` elementwise."""
    out = np.empty(dp.shape[0])
    for i in range(dp.shape[0]):
        out[i] = _rsqrt(dp[i], dp_cr)
    return out


@njit()
def v_valve(x_v: NDArray[np.float64], p_a: NDArray[np.float64], p_b: NDArray[np.float64],
            P: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_valve` elementwise: ``(Q_a, Q_b)``."""
    n = x_v.shape[0]
    qa = np.empty(n)
    qb = np.empty(n)
    for i in range(n):
        qa[i], qb[i] = _valve(x_v[i], p_a[i], p_b[i], P, 0)
    return qa, qb


@njit()
def v_volumes(y: NDArray[np.float64],
              P: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_volumes` elementwise."""
    va = np.empty(y.shape[0])
    vb = np.empty(y.shape[0])
    for i in range(y.shape[0]):
        va[i], vb[i] = _volumes(y[i], P, 0)
    return va, vb


@njit()
def v_beta(p: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_beta` elementwise."""
    out = np.empty(p.shape[0])
    for i in range(p.shape[0]):
        out[i] = _beta(p[i], P, 0)
    return out


@njit()
def v_stop(y: NDArray[np.float64], ydot: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_stop` elementwise."""
    out = np.empty(y.shape[0])
    for i in range(y.shape[0]):
        out[i] = _stop(y[i], ydot[i], P, 0)
    return out


@njit()
def v_cyl(p_a: NDArray[np.float64], p_b: NDArray[np.float64], ydot: NDArray[np.float64],
          P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_cyl` elementwise."""
    out = np.empty(p_a.shape[0])
    for i in range(p_a.shape[0]):
        out[i] = _cyl(p_a[i], p_b[i], ydot[i], P, 0)
    return out


@njit()
def v_spool(x_v: NDArray[np.float64], u: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_spool` elementwise."""
    out = np.empty(x_v.shape[0])
    for i in range(x_v.shape[0]):
        out[i] = _spool(x_v[i], u[i], P, 0)
    return out


@njit()
def v_pressure_rates(y: NDArray[np.float64], ydot: NDArray[np.float64], p_a: NDArray[np.float64],
                     p_b: NDArray[np.float64], x_v: NDArray[np.float64],
                     P: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Chamber rates of :func:`_hyd` elementwise: ``(dp_a/dt, dp_b/dt)``."""
    n = y.shape[0]
    da = np.empty(n)
    db = np.empty(n)
    for i in range(n):
        r = _hyd(y[i], ydot[i], p_a[i], p_b[i], x_v[i], 0.0, P, 0)
        da[i] = r[2]
        db[i] = r[3]
    return da, db


@njit()
def v_eha_rhs(x: NDArray[np.float64], u: NDArray[np.float64], f_load: NDArray[np.float64],
              P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_eha_f` over ``x (n, 5)``, ``u (n,)``, ``f_load (n,)`` with one parameter vector."""
    n = x.shape[0]
    out = np.empty((n, 5))
    for i in range(n):
        r = _eha_f(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], u[i], f_load[i], P)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4] = r
    return out


@njit()
def v_mount(q: NDArray[np.float64], a: float, b: float,
            off: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_mount` elementwise: ``(L, L', L'')``."""
    n = q.shape[0]
    ell = np.empty(n)
    lev = np.empty(n)
    curv = np.empty(n)
    for i in range(n):
        ell[i], lev[i], curv[i] = _mount(q[i], a, b, off)
    return ell, lev, curv


@njit()
def v_arm_mass(q1: NDArray[np.float64], q2: NDArray[np.float64],
               P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mass matrices ``(n, 2, 2)`` from :func:`_arm_mass` (``P``: ``arm.pack_arm_body``)."""
    n = q1.shape[0]
    out = np.empty((n, 2, 2))
    for i in range(n):
        lev1 = _mount(q1[i], P[J_SA], P[J_SB], P[J_SOFF])[1]
        lev2 = _mount(q2[i], P[J_EA], P[J_EB], P[J_EOFF])[1]
        m00, m01, m11 = _arm_mass(q2[i], lev1, lev2, P)
        out[i, 0, 0] = m00
        out[i, 0, 1] = m01
        out[i, 1, 0] = m01
        out[i, 1, 1] = m11
    return out


@njit()
def v_arm_gravity(q1: NDArray[np.float64], q2: NDArray[np.float64],
                  P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Gravity torques ``(n, 2)`` from :func:`_arm_gravity`."""
    n = q1.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        out[i, 0], out[i, 1] = _arm_gravity(q1[i], q2[i], P)
    return out


@njit()
def v_arm_bias(q1: NDArray[np.float64], q2: NDArray[np.float64], w1: NDArray[np.float64],
               w2: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """``C q' + g`` ``(n, 2)`` from :func:`_arm_bias`."""
    n = q1.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        _, lev1, curv1 = _mount(q1[i], P[J_SA], P[J_SB], P[J_SOFF])
        _, lev2, curv2 = _mount(q2[i], P[J_EA], P[J_EB], P[J_EOFF])
        out[i, 0], out[i, 1] = _arm_bias(q1[i], q2[i], w1[i], w2[i], lev1, curv1, lev2, curv2, P)
    return out


@njit()
def v_arm_accel(q1: NDArray[np.float64], q2: NDArray[np.float64], w1: NDArray[np.float64],
                w2: NDArray[np.float64], t0: NDArray[np.float64], t1: NDArray[np.float64],
                P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Joint accelerations ``M^-1 (tau - C q' - g)`` ``(n, 2)``, as inside :func:`_arm_fk`."""
    n = q1.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        _, lev1, curv1 = _mount(q1[i], P[J_SA], P[J_SB], P[J_SOFF])
        _, lev2, curv2 = _mount(q2[i], P[J_EA], P[J_EB], P[J_EOFF])
        m00, m01, m11 = _arm_mass(q2[i], lev1, lev2, P)
        b0, b1 = _arm_bias(q1[i], q2[i], w1[i], w2[i], lev1, curv1, lev2, curv2, P)
        out[i, 0], out[i, 1] = _solve2(m00, m01, m11, t0[i] - b0, t1[i] - b1)
    return out


@njit()
def v_tip_torque(q1: NDArray[np.float64], q2: NDArray[np.float64], fx: NDArray[np.float64],
                 fy: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """``J^T f`` ``(n, 2)`` from :func:`_tip_torque`."""
    n = q1.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        out[i, 0], out[i, 1] = _tip_torque(q1[i], q2[i], fx[i], fy[i], P)
    return out


@njit()
def v_tip_jac(q1: NDArray[np.float64], q2: NDArray[np.float64],
              P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tip Jacobians ``(n, 2, 2)`` from :func:`_tip_jac`."""
    n = q1.shape[0]
    out = np.empty((n, 2, 2))
    for i in range(n):
        out[i, 0, 0], out[i, 0, 1], out[i, 1, 0], out[i, 1, 1] = _tip_jac(q1[i], q2[i], P)
    return out


# ---- steady state: the flow-balanced chamber pressures of a moving piston ---------------------------
@njit()
def _sgn(x: float) -> float:
    """``numpy.sign`` of a float (NaN stays NaN)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x  # 0.0, -0.0 or NaN


@njit()
def _fb_parts(p_a: float, force: float, yd: float, P: NDArray[np.float64]) -> tuple[float, float, float]:
    """``p_b`` from the force balance and the two chambers' flow demands ``A y' + Q_leak``."""
    p_b = (P[I_AA] * p_a - force) / P[I_AB]
    leak = P[I_CTL] * (p_a - p_b)
    return p_b, P[I_AA] * yd + leak, P[I_AB] * yd + leak


@njit()
def _fb_spool(p_a: float, dem_a: float, P: NDArray[np.float64]) -> float:
    """Spool opening whose cap-side metering flow equals the demand ``dem_a``."""
    drop = P[I_PS] - p_a if dem_a >= 0.0 else p_a - P[I_PR]
    return dem_a / (P[I_KQ] * _rsqrt(drop, P[I_DPCR]))


@njit()
def _fb_resid(p_a: float, force: float, yd: float, P: NDArray[np.float64]) -> float:
    p_b, dem_a, dem_b = _fb_parts(p_a, force, yd, P)
    return _valve(_fb_spool(p_a, dem_a, P), p_a, p_b, P, 0)[1] - dem_b


@njit()
def flow_balance(force: float, yd: float, P: NDArray[np.float64], n_iter: int) -> tuple[float, float, float]:
    """Pressures and spool ``(p_a, p_b, x_v)`` at which both chambers are steady while moving at ``yd``.

    Solves ``p_a A_a - p_b A_b = force`` [N] with ``Q_a = A_a y' + Q_leak`` and ``Q_b = A_b y' +
    Q_leak`` from one spool opening (eq. (2)-(3) with ``dp/dt = 0``) by ``n_iter`` bisections on
    ``p_a``, starting from the static solution (leakage balanced by the metering edges,
    ``p_a + p_b = p_s + p_r``); where no such state exists inside ``[p_r, p_s]`` the static
    pressures are kept and ``x_v`` balances the cap side only.
    """
    a_a, a_b, p_s, p_r = P[I_AA], P[I_AB], P[I_PS], P[I_PR]
    p_a0 = (force + a_b * (p_s + p_r)) / (a_a + a_b)
    p_b0 = p_s + p_r - p_a0
    lo_f = (force + a_b * p_r) / a_a
    hi_f = (force + a_b * p_s) / a_a
    lo = (lo_f if (lo_f >= p_r or lo_f != lo_f) else p_r) + 1.0
    hi = (hi_f if (hi_f <= p_s or hi_f != hi_f) else p_s) - 1.0
    ok = lo < hi
    if not ok:
        lo = p_a0
        hi = p_a0
    r_lo = _fb_resid(lo, force, yd, P)
    r_hi = _fb_resid(hi, force, yd, P)
    ok = ok and _sgn(r_lo) * _sgn(r_hi) < 0.0
    for _ in range(n_iter):
        mid = 0.5 * (lo + hi)
        r_mid = _fb_resid(mid, force, yd, P)
        if _sgn(r_mid) == _sgn(r_lo):
            lo = mid
            r_lo = r_mid
        else:
            hi = mid
    p_a = 0.5 * (lo + hi) if ok else p_a0
    p_b, dem_a, _ = _fb_parts(p_a, force, yd, P)
    if not ok:
        p_b = p_b0
    return p_a, p_b, _fb_spool(p_a, dem_a, P)


@njit()
def v_flow_balance(force: NDArray[np.float64], yd: NDArray[np.float64], P: NDArray[np.float64],
                   n_iter: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`flow_balance` elementwise."""
    n = force.shape[0]
    pa = np.empty(n)
    pb = np.empty(n)
    xv = np.empty(n)
    for i in range(n):
        pa[i], pb[i], xv[i] = flow_balance(force[i], yd[i], P, n_iter)
    return pa, pb, xv
