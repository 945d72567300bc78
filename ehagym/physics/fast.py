"""Compiled (numba) physics core: scalar kernels and batched sub-stepping loops.

Optional: needs the ``fast`` extra (``pip install ehagym[fast]``, i.e. numba). ``import ehagym``
and ``import ehagym.physics.fast`` never require numba; check :data:`AVAILABLE` (and
:data:`UNAVAILABLE_REASON`) or call :func:`require` before choosing this path. Without numba the
kernels below are still defined, as plain (slow) Python, so that the module imports.

The kernels mirror :func:`ehagym.physics.eha.derivative` operation by operation (same
regularized orifice, cavitation floor, end stops, spool and input saturation) and the RK4
zero-order-hold loop of :func:`ehagym.physics.integrate.rk4_hold`; they are compiled with
``fastmath=False`` so that results are reproducible and agree with the numpy reference path to
rounding (checked in ``tests/test_fast.py``).

Parameters are passed as a flat ``float64`` array built by :func:`pack` (one row per env for the
batched kernels, so every env of a batch may have its own randomized plant).

Kernels
-------
eha_rhs(x, u, f_load, P)
    ``dx/dt`` for a batch ``x (N, 5)``, ``u (N,)``, ``f_load (N,)``, ``P (N, N_PARAMS)``.
eha_step(x, u, f_load, P, dt, n_sub)
    One control period for one actuator: ``x (5,)``, ``P (N_PARAMS,)``, returns the new state.
eha_step_batch(x, u, f_load, P, dt, n_sub)
    One control period for a batch (``prange`` over envs), returns the new states ``(N, 5)``.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numpy.typing import NDArray

from ehagym.physics.eha import BETA_FLOOR
from ehagym.physics.params import EHAParams

__all__ = [
    "AVAILABLE",
    "N_PARAMS",
    "UNAVAILABLE_REASON",
    "eha_rhs",
    "eha_step",
    "eha_step_batch",
    "pack",
    "pack_batch",
    "require",
]

try:  # numba is optional (extra "fast")
    import numba as _nb

    AVAILABLE: bool = os.environ.get("EHAGYM_DISABLE_NUMBA", "") in ("", "0")
    UNAVAILABLE_REASON: str = "" if AVAILABLE else "disabled by EHAGYM_DISABLE_NUMBA"
except ImportError as _err:  # pragma: no cover - exercised only without numba
    _nb = None
    AVAILABLE = False
    UNAVAILABLE_REASON = f"numba is not installed ({_err}); install the extra: pip install 'ehagym[fast]'"


def _njit(parallel: bool = False):  # noqa: ANN202 - decorator factory
    """``numba.njit(cache=True, fastmath=False)`` when numba is usable, else the identity."""
    if AVAILABLE:
        return _nb.njit(cache=True, fastmath=False, parallel=parallel, error_model="numpy")
    return lambda f: f


if AVAILABLE:
    prange = _nb.prange
else:  # pragma: no cover
    prange = range


def require() -> None:
    """Raise :class:`ImportError` with the reason when the compiled path is unavailable."""
    if not AVAILABLE:
        raise ImportError(f"ehagym.physics.fast is unavailable: {UNAVAILABLE_REASON}")


# ---- flat parameter layout ---------------------------------------------------------------------
# Indices into the packed parameter vector of one actuator (module constants: numba freezes them).
I_M, I_K, I_B, I_AA, I_AB, I_BETA, I_CTL, I_KQ, I_KSV, I_TSV = range(10)
I_XVMAX, I_UMAX, I_PS, I_PR, I_HALF, I_DPCR, I_PVAP, I_PCAV, I_KSTOP, I_CSTOP = range(10, 20)
I_V0A, I_V0B = 20, 21
#: Length of one actuator's packed parameter vector.
N_PARAMS = 22


def pack(params: EHAParams) -> NDArray[np.float64]:
    """Flatten an :class:`EHAParams` into the kernels' parameter vector (derived values included).

    Parameters
    ----------
    params : EHAParams
        Plant parameters.

    Returns
    -------
    ndarray, shape (N_PARAMS,)
        ``[m, K, b, A_a, A_b, beta_e, C_tl, K_q, K_sv, T_sv, x_vmax, u_max, p_s, p_r, stroke/2,
        dp_cr, p_vap, p_cav, k_stop, c_stop, V_0a, V_0b]`` in SI.
    """
    p = params
    out = np.empty(N_PARAMS)
    out[I_M], out[I_K], out[I_B], out[I_AA], out[I_AB] = p.m, p.K, p.b, p.A_a, p.A_b
    out[I_BETA], out[I_CTL], out[I_KQ], out[I_KSV], out[I_TSV] = p.beta_e, p.C_tl, p.K_q, p.K_sv, p.T_sv
    out[I_XVMAX], out[I_UMAX], out[I_PS], out[I_PR] = p.x_vmax, p.u_max, p.p_s, p.p_r
    out[I_HALF], out[I_DPCR], out[I_PVAP], out[I_PCAV] = 0.5 * p.stroke, p.dp_cr, p.p_vap, p.p_cav
    out[I_KSTOP], out[I_CSTOP], out[I_V0A], out[I_V0B] = p.k_stop, p.c_stop, p.V_0a, p.V_0b
    return out


def pack_batch(params: EHAParams | list[EHAParams] | tuple[EHAParams, ...], n: int) -> NDArray[np.float64]:
    """Packed parameters for a batch of ``n`` envs, shape ``(n, N_PARAMS)``.

    ``params`` is one parameter set (repeated for every env) or a sequence of ``n`` of them.
    """
    if isinstance(params, EHAParams):
        return np.tile(pack(params), (n, 1))
    if len(params) != n:
        raise ValueError(f"got {len(params)} parameter sets for a batch of {n}")
    return np.stack([pack(p) for p in params])


# ---- scalar right-hand side ----------------------------------------------------------------------
@_njit()
def _rsqrt(dp: float, dp_cr: float) -> float:
    """Regularized signed square root, as :func:`ehagym.physics.eha.regularized_sqrt`."""
    return dp / math.sqrt(math.sqrt(dp * dp + dp_cr * dp_cr))


@_njit()
def _hyd(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float, P: NDArray[np.float64],
         o: int) -> tuple[float, float, float, float, float]:
    """Hydraulic part of one actuator: ``(f_cyl, f_stop, dp_a/dt, dp_b/dt, dx_v/dt)``.

    ``f_cyl = p_a A_a - p_b A_b - b ydot`` and ``f_stop`` is the end-stop force [N]; ``P[o:o+N_PARAMS]``
    holds the actuator's packed parameters. Mirrors ``eha.cylinder_force``, ``end_stop_force``,
    ``pressure_rates`` and ``spool_rate``.
    """
    x_vmax = P[o + I_XVMAX]
    p_s = P[o + I_PS]
    p_r = P[o + I_PR]
    dp_cr = P[o + I_DPCR]
    a_a = P[o + I_AA]
    a_b = P[o + I_AB]
    # end stops (push-only spring-damper)
    half = P[o + I_HALF]
    over = max(y - half, 0.0)
    under = min(y + half, 0.0)
    f_stop = 0.0
    if over > 0.0:
        f_stop += min(-P[o + I_KSTOP] * over - P[o + I_CSTOP] * ydot, 0.0)
    if under < 0.0:
        f_stop += max(-P[o + I_KSTOP] * under - P[o + I_CSTOP] * ydot, 0.0)
    f_cyl = a_a * p_a - a_b * p_b - P[o + I_B] * ydot
    # orifice flows with the spool clipped to its travel
    # (numpy evaluates both metering edges and multiplies the closed one by 0; skipping it gives
    # the same value up to the sign of a zero flow)
    xc = min(max(x_v, -x_vmax), x_vmax)
    kq = P[o + I_KQ]
    if xc > 0.0:
        q_a = kq * (xc * _rsqrt(p_s - p_a, dp_cr))
        q_b = kq * (xc * _rsqrt(p_b - p_r, dp_cr))
    elif xc < 0.0:
        q_a = kq * (xc * _rsqrt(p_a - p_r, dp_cr))
        q_b = kq * (xc * _rsqrt(p_s - p_b, dp_cr))
    else:
        q_a = 0.0
        q_b = 0.0
    # chamber continuity with the cavitation floor of the bulk modulus
    v_a = P[o + I_V0A] + a_a * y
    v_b = P[o + I_V0B] - a_b * y
    beta = P[o + I_BETA]
    p_cav = P[o + I_PCAV]
    beta_a = beta
    beta_b = beta
    if p_a < p_cav:  # (p - p_vap) / (p_cav - p_vap) >= 1 exactly when p >= p_cav
        p_vap = P[o + I_PVAP]
        beta_a = beta * min(max((p_a - p_vap) / (p_cav - p_vap), BETA_FLOOR), 1.0)
    if p_b < p_cav:
        p_vap = P[o + I_PVAP]
        beta_b = beta * min(max((p_b - p_vap) / (p_cav - p_vap), BETA_FLOOR), 1.0)
    q_leak = P[o + I_CTL] * (p_a - p_b)
    dp_a = beta_a / v_a * (q_a - a_a * ydot - q_leak)
    dp_b = beta_b / v_b * (a_b * ydot + q_leak - q_b)
    # spool, eq. (5), with input and travel saturation
    umax = P[o + I_UMAX]
    uc = min(max(u, -umax), umax)
    rate = (P[o + I_KSV] * uc - x_v) / P[o + I_TSV]
    if (x_v >= x_vmax and rate > 0.0) or (x_v <= -x_vmax and rate < 0.0):
        rate = 0.0
    return f_cyl, f_stop, dp_a, dp_b, rate


@_njit()
def _eha_f(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float, f_load: float,
           P: NDArray[np.float64]) -> tuple[float, float, float, float, float]:
    """Scalar single-EHA right-hand side, as :func:`ehagym.physics.eha.derivative`."""
    f_cyl, f_stop, dp_a, dp_b, dx_v = _hyd(y, ydot, p_a, p_b, x_v, u, P, 0)
    # same order of operations as eha.derivative: (cylinder_force - K y - f_load + end_stop) / m
    acc = (f_cyl - P[I_K] * y - f_load + f_stop) / P[I_M]
    return ydot, acc, dp_a, dp_b, dx_v


@_njit()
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


@_njit()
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
        Packed parameters (:func:`pack_batch`).
    """
    n = x.shape[0]
    out = np.empty((n, 5))
    for i in range(n):
        r = _eha_f(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], u[i], f_load[i], P[i])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4] = r
    return out


@_njit()
def eha_step(x: NDArray[np.float64], u: float, f_load: float, P: NDArray[np.float64], dt: float,
             n_sub: int) -> NDArray[np.float64]:
    """Advance one actuator by one control period ``dt`` [s] (``n_sub`` RK4 sub-steps, inputs held).

    Parameters
    ----------
    x : ndarray, shape (5,)
        State [m, m/s, Pa, Pa, m].
    u : float
        Valve voltage [V], held over the period.
    f_load : float
        Load force [N], held over the period.
    P : ndarray, shape (N_PARAMS,)
        Packed parameters (:func:`pack`).
    dt : float
        Control period [s].
    n_sub : int
        Number of RK4 sub-steps.

    Returns
    -------
    ndarray, shape (5,)
        The state after ``dt``.
    """
    out = np.empty(5)
    _eha_hold(x, u, f_load, P, dt, n_sub, out)
    return out


@_njit(parallel=True)
def eha_step_batch(x: NDArray[np.float64], u: NDArray[np.float64], f_load: NDArray[np.float64],
                   P: NDArray[np.float64], dt: float, n_sub: int) -> NDArray[np.float64]:
    """Advance a batch of actuators by one control period (``prange`` over envs).

    ``x (N, 5)``, ``u (N,)``, ``f_load (N,)``, ``P (N, N_PARAMS)``; returns the new ``(N, 5)``.
    """
    n = x.shape[0]
    out = np.empty((n, 5))
    for i in prange(n):
        _eha_hold(x[i], u[i], f_load[i], P[i], dt, n_sub, out[i])
    return out
