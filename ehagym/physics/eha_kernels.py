"""The single EHA's equations, eq. (2)-(6), as compiled kernels on plain arrays.

This module and :mod:`ehagym.physics.arm_kernels` are the one implementation of the plant's
equations in the package. Every caller (single and vector envs, linearization, feasibility, the
controllers' nominal models, the benchmarks) reaches them through these kernels, directly or
through the array-level functions of :mod:`ehagym.physics.eha`, which only broadcast their inputs
and call the elementwise kernels of :mod:`ehagym.physics.array_kernels`. The readable, literal
transcription of the paper's equations lives in ``tests/oracle.py``; ``tests/test_kernels.py`` checks
the kernels against it to 1e-9 relative.

The kernels know arrays only. An actuator's parameters are a flat ``float64`` vector of
:data:`N_PARAMS` entries at the indices ``I_*`` below, filled by
:func:`ehagym.physics.params.pack` (one row per env for the batched kernels, so every env of a
batch may have its own randomized plant). The hydraulic helpers (``_hyd``, ``_hyd_jac`` and the
scalar forms they call) take an offset ``o`` into that vector, so the arm's two actuators share
them.

Kernels (state ``x = [y, ydot, p_a, p_b, x_v]``):
``eha_rhs(x (N, 5), u (N,), f_load (N,), P (N, N_PARAMS))``, ``eha_jac(x, u, f_load, P)``,
``eha_step(x, u, f_load, P, dt, n_sub, tol=0.0)``, ``eha_step_batch(x, u, f_load, P, dt, n_sub,
tol=0.0, parallel=None)``. Stepping is one control period with the inputs held: RK4 sub-steps
(``tol == 0``) or error-controlled RODAS4 (``tol > 0``, :mod:`ehagym.physics.integrate`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ehagym.physics.integrate import (
    _H_MIN_FRAC,
    _R_STAGES,
    _ros_control,
    _ros_finish,
    _ros_probe_out,
    _ros_stage_point,
    _ros_stage_solve,
    _ros_start,
    _ros_work,
)
from ehagym.physics.jit import PARALLEL_MIN, njit, prange

__all__ = [
    "BETA_FLOOR",
    "EHA_ERR_SCALE",
    "N_PARAMS",
    "eha_jac",
    "eha_rhs",
    "eha_step",
    "eha_step_batch",
]

# ---- flat parameter layout ---------------------------------------------------------------------
# Indices into the packed parameter vector of one actuator (module constants: numba freezes them).
I_M, I_K, I_B, I_AA, I_AB, I_BETA, I_CTL, I_KQ, I_KSV, I_TSV = range(10)
I_XVMAX, I_UMAX, I_PS, I_PR, I_HALF, I_DPCR, I_PVAP, I_PCAV, I_KSTOP, I_CSTOP = range(10, 20)
I_V0A, I_V0B = 20, 21
#: Length of one actuator's packed parameter vector.
N_PARAMS = 22
#: Smallest fraction of ``beta_e`` kept at the cavitation floor (keeps ``dp/dt`` finite, > 0).
BETA_FLOOR = 1e-3


# ---- scalar right-hand side ----------------------------------------------------------------------
@njit()
def _rsqrt(dp: float, dp_cr: float) -> float:
    """Signed square root with a laminar region, ``dp / (dp^2 + dp_cr^2)^(1/4)`` [sqrt(Pa)].

    Equals ``sign(dp) sqrt(|dp|)`` for ``|dp| >> dp_cr`` (Modelica ``regRoot``) and
    ``dp / sqrt(dp_cr)`` near zero, so its slope is at most ``1 / sqrt(dp_cr)``.
    """
    return dp / math.sqrt(math.sqrt(dp * dp + dp_cr * dp_cr))


# Each helper has a scalar form (``*_s``: the arithmetic, on parameter values) and an array form
# (packed parameters ``P[o:o+N_PARAMS]``) for the elementwise kernels. :func:`_hyd` reads the
# parameters once and calls the scalar forms: an inlined call that passes an array costs an atomic
# reference-count update, more than these formulas.
@njit()
def _stop_s(y: float, ydot: float, half: float, k_stop: float, c_stop: float) -> float:
    """End-stop force [N] at ``+-half`` (half the stroke): a push-only spring-damper (zero inside).

    Beyond a stop by ``delta`` it is ``-k_stop delta - c_stop ydot``, never pulling the piston
    into the stop.
    """
    over = max(y - half, 0.0)
    under = min(y + half, 0.0)
    f_stop = 0.0
    if over > 0.0:
        f_stop += min(-k_stop * over - c_stop * ydot, 0.0)
    if under < 0.0:
        f_stop += max(-k_stop * under - c_stop * ydot, 0.0)
    return f_stop


@njit(inline=True)
def _stop(y: float, ydot: float, P: NDArray[np.float64], o: int) -> float:
    """:func:`_stop_s` with the packed parameters."""
    return _stop_s(y, ydot, P[o + I_HALF], P[o + I_KSTOP], P[o + I_CSTOP])


@njit()
def _cyl_s(p_a: float, p_b: float, ydot: float, a_a: float, a_b: float, b: float) -> float:
    """Hydraulic force minus viscous friction, ``p_a A_a - p_b A_b - b ydot`` [N] (eq. (4))."""
    return a_a * p_a - a_b * p_b - b * ydot


@njit(inline=True)
def _cyl(p_a: float, p_b: float, ydot: float, P: NDArray[np.float64], o: int) -> float:
    """:func:`_cyl_s` with the packed parameters."""
    return _cyl_s(p_a, p_b, ydot, P[o + I_AA], P[o + I_AB], P[o + I_B])


@njit()
def _valve_s(x_v: float, p_a: float, p_b: float, x_vmax: float, p_s: float, p_r: float, dp_cr: float,
             kq: float) -> tuple[float, float]:
    """Orifice flows of eq. (2), ``(Q_a, Q_b)`` [m^3/s], with the spool clipped to its travel.

    ``Q_a`` flows into the cap-side chamber, ``Q_b`` out of the rod-side chamber. The square root
    is the regularized :func:`_rsqrt`, so the flow reverses when a chamber is above ``p_s`` or
    below ``p_r``; only the open metering edges are evaluated (a closed edge contributes zero).
    """
    xc = min(max(x_v, -x_vmax), x_vmax)
    if xc > 0.0:
        q_a = kq * (xc * _rsqrt(p_s - p_a, dp_cr))
        q_b = kq * (xc * _rsqrt(p_b - p_r, dp_cr))
    elif xc < 0.0:
        q_a = kq * (xc * _rsqrt(p_a - p_r, dp_cr))
        q_b = kq * (xc * _rsqrt(p_s - p_b, dp_cr))
    else:
        q_a = 0.0
        q_b = 0.0
    return q_a, q_b


@njit(inline=True)
def _valve(x_v: float, p_a: float, p_b: float, P: NDArray[np.float64], o: int) -> tuple[float, float]:
    """:func:`_valve_s` with the packed parameters."""
    return _valve_s(x_v, p_a, p_b, P[o + I_XVMAX], P[o + I_PS], P[o + I_PR], P[o + I_DPCR], P[o + I_KQ])


@njit()
def _beta_s(p: float, beta: float, p_cav: float, p_vap: float) -> float:
    """Effective bulk modulus [Pa] with the cavitation floor.

    ``beta_e`` at and above ``p_cav``; below it falls linearly to ``BETA_FLOOR * beta_e`` at
    ``p_vap`` and stays there.
    """
    if p < p_cav:  # (p - p_vap) / (p_cav - p_vap) >= 1 exactly when p >= p_cav
        return beta * min(max((p - p_vap) / (p_cav - p_vap), BETA_FLOOR), 1.0)
    return beta


@njit(inline=True)
def _beta(p: float, P: NDArray[np.float64], o: int) -> float:
    """:func:`_beta_s` with the packed parameters."""
    return _beta_s(p, P[o + I_BETA], P[o + I_PCAV], P[o + I_PVAP])


@njit(inline=True)
def _volumes(y: float, P: NDArray[np.float64], o: int) -> tuple[float, float]:
    """Chamber volumes ``(V_0a + A_a y, V_0b - A_b y)`` [m^3] at piston position ``y`` [m]."""
    return P[o + I_V0A] + P[o + I_AA] * y, P[o + I_V0B] - P[o + I_AB] * y


@njit()
def _spool_s(x_v: float, u: float, x_vmax: float, umax: float, k_sv: float, t_sv: float) -> float:
    """Spool dynamics, eq. (5), ``dx_v/dt`` [m/s], with input and travel saturation."""
    uc = min(max(u, -umax), umax)
    rate = (k_sv * uc - x_v) / t_sv
    if (x_v >= x_vmax and rate > 0.0) or (x_v <= -x_vmax and rate < 0.0):
        rate = 0.0
    return rate


@njit(inline=True)
def _spool(x_v: float, u: float, P: NDArray[np.float64], o: int) -> float:
    """:func:`_spool_s` with the packed parameters."""
    return _spool_s(x_v, u, P[o + I_XVMAX], P[o + I_UMAX], P[o + I_KSV], P[o + I_TSV])


@njit(inline=True)
def _hyd(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float, P: NDArray[np.float64],
         o: int) -> tuple[float, float, float, float, float]:
    """Hydraulic part of one actuator: ``(f_cyl, f_stop, dp_a/dt, dp_b/dt, dx_v/dt)``.

    ``f_cyl = p_a A_a - p_b A_b - b ydot`` and ``f_stop`` is the end-stop force [N] (eq. (4));
    the chamber rates are eq. (3) with the flows of eq. (2); the spool rate is eq. (5).
    ``P[o:o+N_PARAMS]`` holds the actuator's packed parameters.
    """
    return _hyd_ps(y, ydot, p_a, p_b, x_v, u, P, o, P[o + I_PS])


@njit(inline=True)
def _hyd_ps(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float, P: NDArray[np.float64],
            o: int, p_s: float) -> tuple[float, float, float, float, float]:
    """:func:`_hyd` with the valve's supply pressure ``p_s`` [Pa] given (a finite supply's state)."""
    f_cyl, f_stop, dp_a, dp_b, dx_v, _, _ = _hyd_ps_q(y, ydot, p_a, p_b, x_v, u, P, o, p_s)
    return f_cyl, f_stop, dp_a, dp_b, dx_v


@njit(inline=True)
def _hyd_ps_q(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float, P: NDArray[np.float64],
              o: int, p_s: float,
              spool: bool = True) -> tuple[float, float, float, float, float, float, float]:
    """:func:`_hyd_ps` and the valve's flows ``(Q_a, Q_b)`` [m^3/s] after its five numbers.

    ``spool=False``: the spool rate of eq. (5) is not evaluated (0; a second-order spool's own).
    """
    a_a = P[o + I_AA]
    a_b = P[o + I_AB]
    x_vmax = P[o + I_XVMAX]
    beta = P[o + I_BETA]
    p_cav = P[o + I_PCAV]
    p_vap = P[o + I_PVAP]
    f_stop = _stop_s(y, ydot, P[o + I_HALF], P[o + I_KSTOP], P[o + I_CSTOP])
    f_cyl = _cyl_s(p_a, p_b, ydot, a_a, a_b, P[o + I_B])
    q_a, q_b = _valve_s(x_v, p_a, p_b, x_vmax, p_s, P[o + I_PR], P[o + I_DPCR], P[o + I_KQ])
    # chamber continuity, eq. (3), with the cavitation floor of the bulk modulus
    v_a = P[o + I_V0A] + a_a * y
    v_b = P[o + I_V0B] - a_b * y
    q_leak = P[o + I_CTL] * (p_a - p_b)
    dp_a = _beta_s(p_a, beta, p_cav, p_vap) / v_a * (q_a - a_a * ydot - q_leak)
    dp_b = _beta_s(p_b, beta, p_cav, p_vap) / v_b * (a_b * ydot + q_leak - q_b)
    dx_v = _spool_s(x_v, u, x_vmax, P[o + I_UMAX], P[o + I_KSV], P[o + I_TSV]) if spool else 0.0
    return f_cyl, f_stop, dp_a, dp_b, dx_v, q_a, q_b


@njit(inline=True)
def _eha_f(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float, f_load: float,
           P: NDArray[np.float64]) -> tuple[float, float, float, float, float]:
    """Scalar single-EHA right-hand side, eq. (6): ``dx/dt`` for ``x = [y, ydot, p_a, p_b, x_v]``."""
    f_cyl, f_stop, dp_a, dp_b, dx_v = _hyd(y, ydot, p_a, p_b, x_v, u, P, 0)
    # eq. (4): (cylinder force - K y - F_L + end-stop force) / m
    acc = (f_cyl - P[I_K] * y - f_load + f_stop) / P[I_M]
    return ydot, acc, dp_a, dp_b, dx_v


@njit()
def _eha_hold(x: NDArray[np.float64], u: float, f_load: float, P: NDArray[np.float64], dt: float,
              n_sub: int, out: NDArray[np.float64]) -> None:
    """``n_sub`` RK4 sub-steps of ``dt / n_sub`` with ``u``, ``f_load`` held; writes ``out (5,)``."""
    h = dt / n_sub
    hh = 0.5 * h
    h6 = h / 6.0
    y, yd, pa, pb, xv = x[0], x[1], x[2], x[3], x[4]
    for _ in range(n_sub):
        a0, a1, a2, a3, a4 = _eha_f(y, yd, pa, pb, xv, u, f_load, P)
        b0, b1, b2, b3, b4 = _eha_f(y + hh * a0, yd + hh * a1, pa + hh * a2, pb + hh * a3, xv + hh * a4,
                                    u, f_load, P)
        c0, c1, c2, c3, c4 = _eha_f(y + hh * b0, yd + hh * b1, pa + hh * b2, pb + hh * b3, xv + hh * b4,
                                    u, f_load, P)
        d0, d1, d2, d3, d4 = _eha_f(y + h * c0, yd + h * c1, pa + h * c2, pb + h * c3, xv + h * c4,
                                    u, f_load, P)
        y = y + h6 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        yd = yd + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        pa = pa + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        pb = pb + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        xv = xv + h6 * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
    out[0], out[1], out[2], out[3], out[4] = y, yd, pa, pb, xv


@njit()
def eha_rhs(x: NDArray[np.float64], u: NDArray[np.float64], f_load: NDArray[np.float64],
            P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched single-EHA right-hand side ``dx/dt``, shape ``(N, 5)``.

    Parameters
    ----------
    x : ndarray, shape (N, 5)
        States ``[y, ydot, p_a, p_b, x_v]`` [m, m/s, Pa, Pa, m].
    u, f_load : ndarray, shape (N,)
        Valve voltage [V] and load force [N].
    P : ndarray, shape (N, N_PARAMS)
        Packed parameters (:func:`~ehagym.physics.params.pack_batch`).
    """
    n = x.shape[0]
    out = np.empty((n, 5))
    for i in range(n):
        r = _eha_f(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], u[i], f_load[i], P[i])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4] = r
    return out


# ---- analytic Jacobian of one actuator's hydraulics ----------------------------------------------
@njit()
def _rsqrt_d(dp: float, dp_cr: float) -> float:
    """Return the derivative of :func:`_rsqrt` with respect to ``dp`` [1/sqrt(Pa)]."""
    s = dp * dp + dp_cr * dp_cr
    return (1.0 - 0.5 * dp * dp / s) / math.sqrt(math.sqrt(s))


@njit(inline=True)
def _hyd_jac(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float,
             P: NDArray[np.float64], o: int) -> tuple[float, float, float, float, float, float, float,
                                                      float, float, float, float, float, float]:
    """Partial derivatives of :func:`_hyd` (the mechanical force and the three hydraulic rates).

    Returns ``(dF/dy, dF/dydot, dpa/dy, dpa/dydot, dpa/dpa, dpa/dpb, dpa/dxv, dpb/dy, dpb/dydot,
    dpb/dpa, dpb/dpb, dpb/dxv, dxv/dxv)`` where ``F = f_cyl + f_stop`` (``dF/dp_a = A_a`` and
    ``dF/dp_b = -A_b`` are not returned). At a kink (spool at zero, a stop's contact edge) one
    side's derivative is used: the Jacobian only steers the linearly implicit stages.
    """
    return _hyd_jac_ps(y, ydot, p_a, p_b, x_v, u, P, o, P[o + I_PS])


@njit(inline=True)
def _hyd_jac_ps(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float,
                P: NDArray[np.float64], o: int, p_s: float) -> tuple[float, float, float, float, float, float,
                                                                   float, float, float, float, float, float,
                                                                   float]:
    """:func:`_hyd_jac` with the valve's supply pressure ``p_s`` [Pa] given."""
    x_vmax = P[o + I_XVMAX]
    p_r = P[o + I_PR]
    dp_cr = P[o + I_DPCR]
    a_a = P[o + I_AA]
    a_b = P[o + I_AB]
    k_stop = P[o + I_KSTOP]
    c_stop = P[o + I_CSTOP]
    half = P[o + I_HALF]
    df_dy = 0.0
    df_dyd = -P[o + I_B]
    over = y - half
    if over > 0.0 and -k_stop * over - c_stop * ydot < 0.0:
        df_dy -= k_stop
        df_dyd -= c_stop
    under = y + half
    if under < 0.0 and -k_stop * under - c_stop * ydot > 0.0:
        df_dy -= k_stop
        df_dyd -= c_stop
    kq = P[o + I_KQ]
    inside = -x_vmax < x_v < x_vmax
    xc = min(max(x_v, -x_vmax), x_vmax)
    if xc >= 0.0:
        q_a = kq * (xc * _rsqrt(p_s - p_a, dp_cr))
        q_b = kq * (xc * _rsqrt(p_b - p_r, dp_cr))
        dqa_dpa = -kq * xc * _rsqrt_d(p_s - p_a, dp_cr)
        dqb_dpb = kq * xc * _rsqrt_d(p_b - p_r, dp_cr)
        dqa_dxv = kq * _rsqrt(p_s - p_a, dp_cr) if inside else 0.0
        dqb_dxv = kq * _rsqrt(p_b - p_r, dp_cr) if inside else 0.0
    else:
        q_a = kq * (xc * _rsqrt(p_a - p_r, dp_cr))
        q_b = kq * (xc * _rsqrt(p_s - p_b, dp_cr))
        dqa_dpa = kq * xc * _rsqrt_d(p_a - p_r, dp_cr)
        dqb_dpb = -kq * xc * _rsqrt_d(p_s - p_b, dp_cr)
        dqa_dxv = kq * _rsqrt(p_a - p_r, dp_cr) if inside else 0.0
        dqb_dxv = kq * _rsqrt(p_s - p_b, dp_cr) if inside else 0.0
    v_a, v_b = _volumes(y, P, o)
    beta = P[o + I_BETA]
    p_vap = P[o + I_PVAP]
    span = P[o + I_PCAV] - p_vap
    fa = (p_a - p_vap) / span
    fb = (p_b - p_vap) / span
    dba = beta / span if BETA_FLOOR < fa < 1.0 else 0.0
    dbb = beta / span if BETA_FLOOR < fb < 1.0 else 0.0
    ka = beta * min(max(fa, BETA_FLOOR), 1.0) / v_a
    kb = beta * min(max(fb, BETA_FLOOR), 1.0) / v_b
    ctl = P[o + I_CTL]
    q_leak = ctl * (p_a - p_b)
    r_a = q_a - a_a * ydot - q_leak
    r_b = a_b * ydot + q_leak - q_b
    umax = P[o + I_UMAX]
    uc = min(max(u, -umax), umax)
    rate = (P[o + I_KSV] * uc - x_v) / P[o + I_TSV]
    dxv = 0.0 if (x_v >= x_vmax and rate > 0.0) or (x_v <= -x_vmax and rate < 0.0) else -1.0 / P[o + I_TSV]
    return (df_dy, df_dyd,
            -ka * a_a / v_a * r_a, -ka * a_a, ka * (dqa_dpa - ctl) + dba / v_a * r_a, ka * ctl, ka * dqa_dxv,
            kb * a_b / v_b * r_b, kb * a_b, kb * ctl, kb * (-ctl - dqb_dpb) + dbb / v_b * r_b, -kb * dqb_dxv,
            dxv)


@njit(inline=True)
def _eha_jac(x: NDArray[np.float64], u: float, P: NDArray[np.float64], J: NDArray[np.float64]) -> None:
    """Analytic Jacobian ``d(dx/dt)/dx`` of the single EHA at ``x``, written into ``J (5, 5)``."""
    (df_dy, df_dyd, a_y, a_yd, a_pa, a_pb, a_xv,
     b_y, b_yd, b_pa, b_pb, b_xv, dxv) = _hyd_jac(x[0], x[1], x[2], x[3], x[4], u, P, 0)
    m = P[I_M]
    J[:, :] = 0.0
    J[0, 1] = 1.0
    J[1, 0] = (df_dy - P[I_K]) / m
    J[1, 1] = df_dyd / m
    J[1, 2] = P[I_AA] / m
    J[1, 3] = -P[I_AB] / m
    J[2, 0], J[2, 1], J[2, 2], J[2, 3], J[2, 4] = a_y, a_yd, a_pa, a_pb, a_xv
    J[3, 0], J[3, 1], J[3, 2], J[3, 3], J[3, 4] = b_y, b_yd, b_pa, b_pb, b_xv
    J[4, 4] = dxv


def eha_jac(x: NDArray[np.float64], u: float, f_load: float, P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Analytic Jacobian ``d(dx/dt)/dx`` of the single EHA, shape ``(5, 5)`` (``f_load`` is additive).

    The Jacobian the integrator forms (:func:`_eha_ros` with ``dt == 0``): its compiled code.
    """
    probe = np.empty(30)
    _eha_ros(x, float(u), float(f_load), P, 0.0, 1, 1.0, probe)
    return probe[5:].reshape((5, 5))


# ---- one control period of error-controlled RODAS4 steps -----------------------------------------
#: Per-state error scales of the single EHA [m, m/s, Pa, Pa, m]: the 1 um / 0.1 bar bound and
#: matching ones for velocity and spool.
EHA_ERR_SCALE = np.array([1e-6, 1e-4, 1e4, 1e4, 1e-6])


@njit(inline=True)
def _eha_fvec(x: NDArray[np.float64], u: float, f_load: float, P: NDArray[np.float64],
              out: NDArray[np.float64]) -> None:
    """Vector form of :func:`_eha_f`."""
    out[0], out[1], out[2], out[3], out[4] = _eha_f(x[0], x[1], x[2], x[3], x[4], u, f_load, P)


@njit()
def _eha_ros(x: NDArray[np.float64], u: float, f_load: float, P: NDArray[np.float64], dt: float,
             n_sub: int, tol: float, out: NDArray[np.float64]) -> int:
    """One control period with error-controlled RODAS4 steps (first trial step ``dt / n_sub``).

    Writes the final state into ``out[:5]`` and returns the number of attempted steps. With
    ``dt == 0`` no step is taken: ``out (30,)`` receives ``f(x)`` and then the Jacobian at ``x``
    (row-major), the evaluations the first stage makes (:func:`eha_jac`).
    """
    n = 5
    probe = dt == 0.0
    y = out
    for i in range(n):
        y[i] = x[i]
    fw, ch, piv = _ros_work(n)
    K = fw[0:_R_STAGES]
    J = fw[_R_STAGES:_R_STAGES + n]
    G = fw[_R_STAGES + n:_R_STAGES + 2 * n]
    r = _R_STAGES + 2 * n
    f0, ys, fs = fw[r], fw[r + 1], fw[r + 2]
    t = 0.0
    h = dt / n_sub
    h_min = _H_MIN_FRAC * dt
    tries = 0
    fresh = True
    while dt - t > h_min or (probe and fresh):  # probe: one pass, to the Jacobian
        # one call site of the right-hand side and one of the Jacobian (each inlined: one copy
        # compiles faster), the right-hand side always from ys into fs: at s = 0 the fresh f0 at y
        # (ys = y), then the stage points
        for s in range(_R_STAGES):
            if s > 0:
                _ros_stage_point(y, K, s, ys)
            elif fresh:
                for i in range(n):
                    ys[i] = y[i]
            if s > 0 or fresh:
                _eha_fvec(ys, u, f_load, P, fs)
            if s == 0:
                if fresh:
                    for i in range(n):
                        f0[i] = fs[i]
                    _eha_jac(y, u, P, J)
                    fresh = False
                if probe:
                    break
                h = _ros_start(G, J, ch, piv, fs, f0, t, h, dt, h_min)
            _ros_stage_solve(fs, K, s, ch, G, piv)
        if probe:
            continue
        e = _ros_finish(y, K, EHA_ERR_SCALE, tol)
        tries += 1
        t, h, fresh = _ros_control(y, K, ys, e, t, h, h_min)
    if probe:
        _ros_probe_out(f0, J, out)
    return tries


# ---- public single-EHA stepping kernels ---------------------------------------------------------
@njit()
def _eha_one(x: NDArray[np.float64], u: float, f_load: float, P: NDArray[np.float64], dt: float,
             n_sub: int, tol: float, out: NDArray[np.float64]) -> None:
    """One control period of one actuator, RK4 (``tol == 0``) or RODAS4 (``tol > 0``)."""
    if tol > 0.0:
        _eha_ros(x, u, f_load, P, dt, n_sub, tol, out)
    else:
        _eha_hold(x, u, f_load, P, dt, n_sub, out)


@njit()
def eha_step(x: NDArray[np.float64], u: float, f_load: float, P: NDArray[np.float64], dt: float,
             n_sub: int, tol: float = 0.0) -> NDArray[np.float64]:
    """Advance one actuator by one control period ``dt`` [s], inputs held.

    With ``tol == 0`` (default): ``n_sub`` classical RK4 sub-steps of ``dt / n_sub``. With
    ``tol > 0``: error-controlled RODAS4 steps (linearly implicit, analytic Jacobian) whose
    local error stays below ``tol`` times :data:`EHA_ERR_SCALE`; the first trial step is ``dt / n_sub``.

    Parameters
    ----------
    x : ndarray, shape (5,)
        State [m, m/s, Pa, Pa, m].
    u : float
        Valve voltage [V], held over the period.
    f_load : float
        Load force [N], held over the period.
    P : ndarray, shape (N_PARAMS,)
        Packed parameters (:func:`~ehagym.physics.params.pack`).
    dt : float
        Control period [s].
    n_sub : int
        Number of RK4 sub-steps (with ``tol > 0``: of the first trial step).
    tol : float
        0 for fixed-step RK4; > 0 for error-controlled RODAS4 (validated:
        :data:`~ehagym.physics.integrate.DEFAULT_TOL`).

    Returns
    -------
    ndarray, shape (5,)
        The state after ``dt``.
    """
    out = np.empty(5)
    _eha_one(x, u, f_load, P, dt, n_sub, tol, out)
    return out


@njit()
def _eha_batch_serial(x: NDArray[np.float64], u: NDArray[np.float64], f_load: NDArray[np.float64],
                      P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = np.empty((x.shape[0], 5))
    for i in range(x.shape[0]):
        _eha_one(x[i], u[i], f_load[i], P[i], dt, n_sub, tol, out[i])
    return out


@njit(parallel=True)
def _eha_batch_parallel(x: NDArray[np.float64], u: NDArray[np.float64], f_load: NDArray[np.float64],
                        P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = np.empty((x.shape[0], 5))
    for i in prange(x.shape[0]):
        _eha_one(x[i], u[i], f_load[i], P[i], dt, n_sub, tol, out[i])
    return out


def eha_step_batch(x: NDArray[np.float64], u: NDArray[np.float64], f_load: NDArray[np.float64],
                   P: NDArray[np.float64], dt: float, n_sub: int, tol: float = 0.0,
                   parallel: bool | None = None) -> NDArray[np.float64]:
    """Advance a batch of actuators by one control period.

    Parameters
    ----------
    x : ndarray, shape (N, 5)
        States (C-contiguous float64).
    u, f_load : ndarray, shape (N,)
        Valve voltages [V] and load forces [N], held.
    P : ndarray, shape (N, N_PARAMS)
        Packed parameters, one row per env (:func:`~ehagym.physics.params.pack_batch`).
    dt, n_sub, tol
        As in :func:`eha_step`.
    parallel : bool, optional
        Spread the envs over numba's threads (``prange``); default: when ``N >= PARALLEL_MIN``.

    Returns
    -------
    ndarray, shape (N, 5)
    """
    if parallel is None:
        parallel = x.shape[0] >= PARALLEL_MIN
    kernel = _eha_batch_parallel if parallel else _eha_batch_serial
    return kernel(x, u, f_load, P, float(dt), int(n_sub), float(tol))


