"""The physics, once: compiled scalar kernels of eq. (2)-(6), the arm and the integrators.

This module is the one implementation of the plant's equations in the package. Every caller
(single and vector envs, linearization, feasibility, the controllers' nominal models, the
benchmarks) reaches them through these kernels, directly or through the array-level functions
of :mod:`ehagym.physics.eha`, :mod:`ehagym.physics.arm` and :mod:`ehagym.physics.coupled`, which
only broadcast their inputs and call the kernels below. The readable, literal transcription of
the paper's equations lives in ``tests/oracle.py``; ``tests/test_fast.py`` checks the kernels
against it to 1e-9 relative.

numba is a core dependency. The kernels are compiled with ``fastmath=False`` (IEEE arithmetic in
source order, so results are reproducible); with ``NUMBA_DISABLE_JIT=1`` the very same functions
run as Python and give the same trajectories (``tests/test_fast.py`` runs 200 steps both ways).

Parameters are passed as a flat ``float64`` array built by :func:`pack` (one row per env for the
batched kernels, so every env of a batch may have its own randomized plant).

Kernels
-------
Single EHA (state (5,), ``P`` from :func:`pack` / :func:`pack_batch`):
``eha_rhs(x (N, 5), u (N,), f_load (N,), P (N, .))``, ``eha_jac(x, u, f_load, P)``,
``eha_step(x, u, f_load, P, dt, n_sub, tol=0.0)``, ``eha_step_batch(x, u, f_load, P, dt, n_sub,
tol=0.0, parallel=None)``.

Coupled arm (state (10,), ``P`` from :func:`pack_arm` / :func:`pack_arm_batch`):
``arm_rhs(x (N, 10), u (N, 2), f_tip (N, 2), P (N, .))``, ``arm_jac(x, u, f_tip, P)``,
``arm_step(x, u (2,), f_tip (2,), P, dt, n_sub, tol=0.0)``, ``arm_step_batch(...)``.

Integrators (one family, one code path): stepping over one control period ``dt`` with the inputs
held, ``tol > 0`` gives error-controlled RODAS4 (Hairer & Wanner; linearly implicit, L-stable,
order 4 with an embedded order-3 estimate; analytic Jacobian in every stiff direction) whose local
error stays below ``tol`` times 1 um / 0.1 bar per step, the default of the environments;
``tol == 0`` gives ``n_sub`` fixed classical RK4 sub-steps. :data:`DEFAULT_TOL` = 0.1 is the
validated setting: within 0.23 um and 0.011 bar of Radau on the stress steps and the paper's sines
of both plants (``benchmarks/accuracy.py``, ``tests/test_fast.py``), where RK4 needs a sub-step
of 2.5e-6 s. Batches below :data:`PARALLEL_MIN` envs run on one thread (``parallel=`` forces
either); :func:`set_threads` sets numba's (process-wide) thread count.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba as _nb
import numpy as np
from numpy.typing import NDArray

from ehagym.physics.params import EHAParams

if TYPE_CHECKING:
    from ehagym.physics.arm import ArmParams
    from ehagym.physics.coupled import ArmPlantParams

__all__ = [
    "AVAILABLE",
    "BETA_FLOOR",
    "DEFAULT_TOL",
    "N_PARAMS",
    "N_PARAMS_ARM",
    "PARALLEL_MIN",
    "UNAVAILABLE_REASON",
    "arm_jac",
    "arm_rhs",
    "arm_step",
    "arm_step_batch",
    "eha_jac",
    "eha_rhs",
    "eha_step",
    "eha_step_batch",
    "get_threads",
    "pack",
    "pack_arm",
    "pack_arm_batch",
    "pack_arm_body",
    "pack_batch",
    "require",
    "set_threads",
]

#: The compiled path is always there (numba is a core dependency); kept for callers that check.
AVAILABLE: bool = True
UNAVAILABLE_REASON: str = ""
#: Smallest fraction of ``beta_e`` kept at the cavitation floor (keeps ``dp/dt`` finite, > 0).
BETA_FLOOR = 1e-3

prange = _nb.prange


#: The kernels into which numba inlines their helpers (its IR inliner; see :func:`_njit`): the
#: period kernels (RODAS4 of the EHA; RODAS4 and RK4 of the arm), where a call per right-hand side,
#: Jacobian block, LU and stage that passes arrays costs as much as its arithmetic (an atomic
#: reference count per array), and the elementwise array kernels (one call per element otherwise).
#: Every other caller (the single EHA's RK4 period among them) calls the helpers; helpers of plain
#: numbers (``_valve_s``, ``_rsqrt``, ``_solve2``, ...) are never IR-inlined: LLVM inlines those
#: calls. Each inlined copy is typed, lowered and optimized again, so a period kernel holds one call
#: site of its plant's right-hand side and one of its Jacobian, and the public right-hand side and
#: Jacobian kernels run the period kernel's first stage (``dt == 0``) instead of a copy of their own.
_INLINE_INTO = frozenset({
    "_eha_ros", "_arm_one", "v_rsqrt", "v_valve", "v_volumes", "v_beta", "v_stop",
    "v_cyl", "v_spool", "v_pressure_rates", "v_eha_rhs", "v_mount", "v_arm_mass", "v_arm_gravity",
    "v_arm_bias", "v_arm_accel", "v_tip_torque", "v_tip_jac", "v_flow_balance",
    # the environments' step (ehagym.envs._kernels) and the sensor bank's encoder (scenario.sensors)
    "_serial", "_parallel", "plant_outputs", "_positions",
})


def _inline_here(expr: object, caller_ir: object, callee_ir: object) -> bool:
    """Inline a helper into the kernels of :data:`_INLINE_INTO` (numba's inline cost model).

    Calls inside an inlined helper are seen from the same caller, so they are inlined too; every
    other caller keeps the call.
    """
    return caller_ir.func_id.func_name in _INLINE_INTO  # type: ignore[attr-defined]


def _njit(parallel: bool = False, inline: bool = False):  # noqa: ANN202 - decorator factory
    """``numba.njit(cache=True, fastmath=False)`` (plain Python under ``NUMBA_DISABLE_JIT=1``).

    ``inline``: a helper of the error-controlled kernels, inlined into them (:func:`_inline_here`).
    Inlining moves no arithmetic: the results are bit for bit those of the calls.
    """
    return _nb.njit(cache=True, fastmath=False, parallel=parallel, error_model="numpy",
                    inline=_inline_here if inline else "never")


def require() -> None:
    """Do nothing: the compiled path is always available (numba is a core dependency)."""


def set_threads(n: int | None) -> int:
    """Set numba's thread count for the parallel batch kernels (process-wide); return it.

    ``None`` or ``0`` means every core numba may use (``numba.config.NUMBA_NUM_THREADS``); a
    value above that is capped. Results do not depend on it (each env is integrated by one thread).
    """
    top = int(_nb.config.NUMBA_NUM_THREADS)
    k = top if not n else max(1, min(int(n), top))
    if _nb.config.DISABLE_JIT:
        return k
    _nb.set_num_threads(k)
    return k


def get_threads() -> int:
    """Numba's current thread count (1 under ``NUMBA_DISABLE_JIT=1``)."""
    if _nb.config.DISABLE_JIT:
        return 1
    return int(_nb.get_num_threads())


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
    """Signed square root with a laminar region, ``dp / (dp^2 + dp_cr^2)^(1/4)`` [sqrt(Pa)].

    Equals ``sign(dp) sqrt(|dp|)`` for ``|dp| >> dp_cr`` (Modelica ``regRoot``) and
    ``dp / sqrt(dp_cr)`` near zero, so its slope is at most ``1 / sqrt(dp_cr)``.
    """
    return dp / math.sqrt(math.sqrt(dp * dp + dp_cr * dp_cr))


# Each helper has a scalar form (``*_s``: the arithmetic, on parameter values) and an array form
# (packed parameters ``P[o:o+N_PARAMS]``) for the elementwise kernels. :func:`_hyd` reads the
# parameters once and calls the scalar forms: an inlined call that passes an array costs an atomic
# reference-count update, more than these formulas.
@_njit()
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


@_njit(inline=True)
def _stop(y: float, ydot: float, P: NDArray[np.float64], o: int) -> float:
    """:func:`_stop_s` with the packed parameters."""
    return _stop_s(y, ydot, P[o + I_HALF], P[o + I_KSTOP], P[o + I_CSTOP])


@_njit()
def _cyl_s(p_a: float, p_b: float, ydot: float, a_a: float, a_b: float, b: float) -> float:
    """Hydraulic force minus viscous friction, ``p_a A_a - p_b A_b - b ydot`` [N] (eq. (4))."""
    return a_a * p_a - a_b * p_b - b * ydot


@_njit(inline=True)
def _cyl(p_a: float, p_b: float, ydot: float, P: NDArray[np.float64], o: int) -> float:
    """:func:`_cyl_s` with the packed parameters."""
    return _cyl_s(p_a, p_b, ydot, P[o + I_AA], P[o + I_AB], P[o + I_B])


@_njit()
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


@_njit(inline=True)
def _valve(x_v: float, p_a: float, p_b: float, P: NDArray[np.float64], o: int) -> tuple[float, float]:
    """:func:`_valve_s` with the packed parameters."""
    return _valve_s(x_v, p_a, p_b, P[o + I_XVMAX], P[o + I_PS], P[o + I_PR], P[o + I_DPCR], P[o + I_KQ])


@_njit()
def _beta_s(p: float, beta: float, p_cav: float, p_vap: float) -> float:
    """Effective bulk modulus [Pa] with the cavitation floor.

    ``beta_e`` at and above ``p_cav``; below it falls linearly to ``BETA_FLOOR * beta_e`` at
    ``p_vap`` and stays there.
    """
    if p < p_cav:  # (p - p_vap) / (p_cav - p_vap) >= 1 exactly when p >= p_cav
        return beta * min(max((p - p_vap) / (p_cav - p_vap), BETA_FLOOR), 1.0)
    return beta


@_njit(inline=True)
def _beta(p: float, P: NDArray[np.float64], o: int) -> float:
    """:func:`_beta_s` with the packed parameters."""
    return _beta_s(p, P[o + I_BETA], P[o + I_PCAV], P[o + I_PVAP])


@_njit(inline=True)
def _volumes(y: float, P: NDArray[np.float64], o: int) -> tuple[float, float]:
    """Chamber volumes ``(V_0a + A_a y, V_0b - A_b y)`` [m^3] at piston position ``y`` [m]."""
    return P[o + I_V0A] + P[o + I_AA] * y, P[o + I_V0B] - P[o + I_AB] * y


@_njit()
def _spool_s(x_v: float, u: float, x_vmax: float, umax: float, k_sv: float, t_sv: float) -> float:
    """Spool dynamics, eq. (5), ``dx_v/dt`` [m/s], with input and travel saturation."""
    uc = min(max(u, -umax), umax)
    rate = (k_sv * uc - x_v) / t_sv
    if (x_v >= x_vmax and rate > 0.0) or (x_v <= -x_vmax and rate < 0.0):
        rate = 0.0
    return rate


@_njit(inline=True)
def _spool(x_v: float, u: float, P: NDArray[np.float64], o: int) -> float:
    """:func:`_spool_s` with the packed parameters."""
    return _spool_s(x_v, u, P[o + I_XVMAX], P[o + I_UMAX], P[o + I_KSV], P[o + I_TSV])


@_njit(inline=True)
def _hyd(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float, P: NDArray[np.float64],
         o: int) -> tuple[float, float, float, float, float]:
    """Hydraulic part of one actuator: ``(f_cyl, f_stop, dp_a/dt, dp_b/dt, dx_v/dt)``.

    ``f_cyl = p_a A_a - p_b A_b - b ydot`` and ``f_stop`` is the end-stop force [N] (eq. (4));
    the chamber rates are eq. (3) with the flows of eq. (2); the spool rate is eq. (5).
    ``P[o:o+N_PARAMS]`` holds the actuator's packed parameters.
    """
    a_a = P[o + I_AA]
    a_b = P[o + I_AB]
    x_vmax = P[o + I_XVMAX]
    beta = P[o + I_BETA]
    p_cav = P[o + I_PCAV]
    p_vap = P[o + I_PVAP]
    f_stop = _stop_s(y, ydot, P[o + I_HALF], P[o + I_KSTOP], P[o + I_CSTOP])
    f_cyl = _cyl_s(p_a, p_b, ydot, a_a, a_b, P[o + I_B])
    q_a, q_b = _valve_s(x_v, p_a, p_b, x_vmax, P[o + I_PS], P[o + I_PR], P[o + I_DPCR], P[o + I_KQ])
    # chamber continuity, eq. (3), with the cavitation floor of the bulk modulus
    v_a = P[o + I_V0A] + a_a * y
    v_b = P[o + I_V0B] - a_b * y
    q_leak = P[o + I_CTL] * (p_a - p_b)
    dp_a = _beta_s(p_a, beta, p_cav, p_vap) / v_a * (q_a - a_a * ydot - q_leak)
    dp_b = _beta_s(p_b, beta, p_cav, p_vap) / v_b * (a_b * ydot + q_leak - q_b)
    return f_cyl, f_stop, dp_a, dp_b, _spool_s(x_v, u, x_vmax, P[o + I_UMAX], P[o + I_KSV], P[o + I_TSV])


@_njit(inline=True)
def _eha_f(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float, f_load: float,
           P: NDArray[np.float64]) -> tuple[float, float, float, float, float]:
    """Scalar single-EHA right-hand side, eq. (6): ``dx/dt`` for ``x = [y, ydot, p_a, p_b, x_v]``."""
    f_cyl, f_stop, dp_a, dp_b, dx_v = _hyd(y, ydot, p_a, p_b, x_v, u, P, 0)
    # eq. (4): (cylinder force - K y - F_L + end-stop force) / m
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


# ---- analytic Jacobian of one actuator's hydraulics ----------------------------------------------
@_njit()
def _rsqrt_d(dp: float, dp_cr: float) -> float:
    """Return the derivative of :func:`_rsqrt` with respect to ``dp`` [1/sqrt(Pa)]."""
    s = dp * dp + dp_cr * dp_cr
    return (1.0 - 0.5 * dp * dp / s) / math.sqrt(math.sqrt(s))


@_njit(inline=True)
def _hyd_jac(y: float, ydot: float, p_a: float, p_b: float, x_v: float, u: float,
             P: NDArray[np.float64], o: int) -> tuple[float, float, float, float, float, float, float,
                                                      float, float, float, float, float, float]:
    """Partial derivatives of :func:`_hyd` (the mechanical force and the three hydraulic rates).

    Returns ``(dF/dy, dF/dydot, dpa/dy, dpa/dydot, dpa/dpa, dpa/dpb, dpa/dxv, dpb/dy, dpb/dydot,
    dpb/dpa, dpb/dpb, dpb/dxv, dxv/dxv)`` where ``F = f_cyl + f_stop`` (``dF/dp_a = A_a`` and
    ``dF/dp_b = -A_b`` are not returned). At a kink (spool at zero, a stop's contact edge) one
    side's derivative is used: the Jacobian only steers the linearly implicit stages.
    """
    x_vmax = P[o + I_XVMAX]
    p_s = P[o + I_PS]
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


@_njit(inline=True)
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


# ---- linearly implicit stepping: RODAS4 with error control ---------------------------------------
# RODAS4 (Hairer & Wanner, Solving ODEs II, sec. IV.7: order 4, embedded order 3, L-stable, stiffly
# accurate), in the form  G = I / (h gamma) - J;  Y_i = y + sum_j a_ij K_j;
# G K_i = f(Y_i) + sum_j c_ij / h K_j;  y+ = y + sum_j m_j K_j;  local error estimate = K_6.
_R_GAMMA = 0.25
_R_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1.544, 0.0, 0.0, 0.0, 0.0],
    [0.9466785280815826, 0.2557011698983284, 0.0, 0.0, 0.0],
    [3.314825187068521, 2.896124015972201, 0.9986419139977817, 0.0, 0.0],
    [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 0.0],
    [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0],
])
_R_C = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [-5.6688, 0.0, 0.0, 0.0, 0.0],
    [-2.430093356833875, -0.2063599157091915, 0.0, 0.0, 0.0],
    [-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0.0, 0.0],
    [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.7089089320616, 0.0],
    [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054],
])
_R_M = np.array([1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0, 1.0])
_R_STAGES = 6
#: Error-controller limits: step growth/shrink factors and the smallest step as a fraction of dt.
_FAC_MAX, _FAC_MIN, _SAFETY, _H_MIN_FRAC = 5.0, 0.2, 0.9, 1e-7
#: Default tolerance of the error-controlled stepping (local error <= tol * the per-state scales).
DEFAULT_TOL = 0.1
#: Per-state error scales of the single EHA [m, m/s, Pa, Pa, m]: the 1 um / 0.1 bar bound and
#: matching ones for velocity and spool.
EHA_ERR_SCALE = np.array([1e-6, 1e-4, 1e4, 1e4, 1e-6])


@_njit(inline=True)
def _lu(G: NDArray[np.float64], piv: NDArray[np.int64]) -> None:
    """In-place LU factorization with partial pivoting of a small dense matrix."""
    n = G.shape[0]
    for k in range(n):
        p = k
        big = abs(G[k, k])
        for i in range(k + 1, n):
            if abs(G[i, k]) > big:
                big = abs(G[i, k])
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                t = G[k, j]
                G[k, j] = G[p, j]
                G[p, j] = t
        inv = 1.0 / G[k, k]
        for i in range(k + 1, n):
            G[i, k] *= inv
            g = G[i, k]
            if g != 0.0:
                for j in range(k + 1, n):
                    G[i, j] -= g * G[k, j]


@_njit(inline=True)
def _lu_solve(G: NDArray[np.float64], piv: NDArray[np.int64], B: NDArray[np.float64], s: int) -> None:
    """Solve ``G z = B[s]`` in place (row ``s`` of ``B``) with the factors of :func:`_lu`.

    Indexing the row instead of passing a view of it keeps reference counting out of the stages.
    """
    n = G.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            t = B[s, k]
            B[s, k] = B[s, p]
            B[s, p] = t
    for i in range(1, n):
        acc = B[s, i]
        for j in range(i):
            acc -= G[i, j] * B[s, j]
        B[s, i] = acc
    for i in range(n - 1, -1, -1):
        acc = B[s, i]
        for j in range(i + 1, n):
            acc -= G[i, j] * B[s, j]
        B[s, i] = acc / G[i, i]


@_njit(inline=True)
def _ros_form(G: NDArray[np.float64], J: NDArray[np.float64], h: float, piv: NDArray[np.int64]) -> None:
    """``G = I / (h gamma) - J``, factorized in place."""
    n = J.shape[0]
    d = 1.0 / (h * _R_GAMMA)
    for i in range(n):
        for j in range(n):
            G[i, j] = -J[i, j]
        G[i, i] += d
    _lu(G, piv)


@_njit(inline=True)
def _ros_coeffs(h: float, ch: NDArray[np.float64]) -> None:
    """``ch[s, j] = c_sj / h`` (as ``c_sj * (1 / h)``) for the stages of step size ``h``."""
    inv_h = 1.0 / h
    for s in range(1, _R_STAGES):
        for j in range(s):
            ch[s, j] = _R_C[s, j] * inv_h


@_njit(inline=True)
def _ros_stage_point(y: NDArray[np.float64], K: NDArray[np.float64], s: int,
                     out: NDArray[np.float64]) -> None:
    """Stage point ``Y_s = y + sum_{j<s} a_sj K_j``."""
    for i in range(y.shape[0]):
        acc = y[i]
        for j in range(s):
            acc += _R_A[s, j] * K[j, i]
        out[i] = acc


@_njit(inline=True)
def _ros_stage_solve(fs: NDArray[np.float64], K: NDArray[np.float64], s: int, ch: NDArray[np.float64],
                     G: NDArray[np.float64], piv: NDArray[np.int64]) -> None:
    """``K_s = G^-1 (f(Y_s) + sum_{j<s} c_sj / h K_j)`` (``ch`` from :func:`_ros_coeffs`)."""
    for i in range(fs.shape[0]):
        acc = fs[i]
        for j in range(s):
            acc += ch[s, j] * K[j, i]
        K[s, i] = acc
    _lu_solve(G, piv, K, s)


@_njit(inline=True)
def _ros_work(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Scratch of one error-controlled period of an ``n``-state plant, in three allocations.

    ``fw (_R_STAGES + 2 n + 6, n)``: rows ``K`` (the stages), ``J``, ``G``, then six vectors
    (``f0``, ``ys``, ``fs`` and three the plant may use); ``ch (_R_STAGES + 1, 2 _R_STAGES)``: row
    ``0 < s < _R_STAGES`` holds the ``c_sj / h`` of :func:`_ros_coeffs`, rows 0 and
    ``_R_STAGES`` are free for the plant;
    ``piv (n,)`` int64: the pivots.
    """
    return (np.empty((_R_STAGES + 2 * n + 6, n)), np.empty((_R_STAGES + 1, 2 * _R_STAGES)),
            np.empty(n, np.int64))


@_njit(inline=True)
def _ros_finish(y: NDArray[np.float64], K: NDArray[np.float64], scale: NDArray[np.float64],
                tol: float) -> float:
    """Scaled local error ``max_i |K_6,i| / (tol scale_i)``; NaN counts as a failed step."""
    e = 0.0
    last = _R_STAGES - 1
    for i in range(y.shape[0]):
        r = abs(K[last, i]) / (tol * scale[i])
        if not r <= e:  # also catches NaN
            e = r if r == r else 1e300
    return e


@_njit(inline=True)
def _ros_accept(y: NDArray[np.float64], K: NDArray[np.float64], ys: NDArray[np.float64]) -> None:
    """``y += sum_j m_j K_j``, given the last stage point ``ys`` (stiffly accurate method).

    ``m_j = a_6j`` for ``j < 6`` and ``m_6 = 1``, so the sum in order is ``Y_6 + K_6`` exactly.
    """
    for i in range(y.shape[0]):
        y[i] = ys[i] + K[_R_STAGES - 1, i]


@_njit(inline=True)
def _ros_start(G: NDArray[np.float64], J: NDArray[np.float64], ch: NDArray[np.float64],
               piv: NDArray[np.int64], fs: NDArray[np.float64], f0: NDArray[np.float64], t: float, h: float,
               dt: float, h_min: float) -> float:
    """Stage 0 of an attempt at ``t`` [s]: the step size (the period's last step ends on ``dt``).

    Forms ``G`` (:func:`_ros_form`) and the ``c_sj / h`` (:func:`_ros_coeffs`) for it and sets
    ``fs = f0``, the first stage's right-hand side; returns the step size [s].
    """
    if t + h >= dt - h_min or t + 1.05 * h > dt:
        h = dt - t
    _ros_form(G, J, h, piv)
    _ros_coeffs(h, ch)
    for i in range(f0.shape[0]):
        fs[i] = f0[i]
    return h


@_njit(inline=True)
def _ros_control(y: NDArray[np.float64], K: NDArray[np.float64], ys: NDArray[np.float64], e: float,
                 t: float, h: float, h_min: float) -> tuple[float, float, bool]:
    """Accept the attempt (``y`` advanced, :func:`_ros_accept`) or reject it, given its error ``e``.

    Returns the time reached [s], the next step size [s] and whether the step was accepted (the
    next attempt then starts from a fresh right-hand side and Jacobian).
    """
    if e <= 1.0 or h <= h_min:
        _ros_accept(y, K, ys)
        return t + h, h * _ros_factor(e, True), True
    return t, h * _ros_factor(e, False), False


@_njit(inline=True)
def _ros_probe_out(f0: NDArray[np.float64], J: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """A period kernel's answer with ``dt == 0``: ``f0`` into ``out[:n]``, then ``J`` row-major."""
    n = f0.shape[0]
    for i in range(n):
        for j in range(n):
            out[n + n * i + j] = J[i, j]
    for i in range(n):
        out[i] = f0[i]


@_njit()
def _ros_factor(e: float, accepted: bool) -> float:
    """Step-size factor from the scaled error ``e`` (order-4 controller, limited)."""
    if e <= 0.0:
        return _FAC_MAX
    fac = _SAFETY * e ** -0.25
    if accepted:
        return min(_FAC_MAX, fac)
    return max(_FAC_MIN, min(fac, 0.9))


@_njit(inline=True)
def _eha_fvec(x: NDArray[np.float64], u: float, f_load: float, P: NDArray[np.float64],
              out: NDArray[np.float64]) -> None:
    """Vector form of :func:`_eha_f`."""
    out[0], out[1], out[2], out[3], out[4] = _eha_f(x[0], x[1], x[2], x[3], x[4], u, f_load, P)


@_njit()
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
#: Batches smaller than this run on one thread: launching a parallel region costs several us (and
#: far more on an oversubscribed machine), more than a few envs' physics.
PARALLEL_MIN = 64


@_njit()
def _eha_one(x: NDArray[np.float64], u: float, f_load: float, P: NDArray[np.float64], dt: float,
             n_sub: int, tol: float, out: NDArray[np.float64]) -> None:
    """One control period of one actuator, RK4 (``tol == 0``) or RODAS4 (``tol > 0``)."""
    if tol > 0.0:
        _eha_ros(x, u, f_load, P, dt, n_sub, tol, out)
    else:
        _eha_hold(x, u, f_load, P, dt, n_sub, out)


@_njit()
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
        Packed parameters (:func:`pack`).
    dt : float
        Control period [s].
    n_sub : int
        Number of RK4 sub-steps (with ``tol > 0``: of the first trial step).
    tol : float
        0 for fixed-step RK4; > 0 for error-controlled RODAS4 (validated: :data:`DEFAULT_TOL`).

    Returns
    -------
    ndarray, shape (5,)
        The state after ``dt``.
    """
    out = np.empty(5)
    _eha_one(x, u, f_load, P, dt, n_sub, tol, out)
    return out


@_njit()
def _eha_batch_serial(x: NDArray[np.float64], u: NDArray[np.float64], f_load: NDArray[np.float64],
                      P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = np.empty((x.shape[0], 5))
    for i in range(x.shape[0]):
        _eha_one(x[i], u[i], f_load[i], P[i], dt, n_sub, tol, out[i])
    return out


@_njit(parallel=True)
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
        Packed parameters, one row per env (:func:`pack_batch`).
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


# ---- coupled arm (two links + two EHAs) ----------------------------------------------------------
# Packed layout: upper actuator [0, N_PARAMS), forearm actuator [N_PARAMS, 2 N_PARAMS), then the arm.
_AO = 2 * N_PARAMS
J_L1, J_L2, J_L1S2, J_S1, J_S2, J_M00C, J_J2, J_G, J_MR1, J_MR2 = range(_AO, _AO + 10)
J_SA, J_SB, J_SOFF, J_SLMID, J_EA, J_EB, J_EOFF, J_ELMID = range(_AO + 10, _AO + 18)
J_ERR = _AO + 18  # four error scales of q1, q2, q1', q2' [rad, rad, rad/s, rad/s]
#: Length of the coupled plant's packed parameter vector.
N_PARAMS_ARM = _AO + 22
#: Error scales of the arm's hydraulic states [Pa, Pa, m] (the joint scales are in the packed vector:
#: 1 um and 1e-4 m/s of cylinder travel mapped through each mount's mid-stroke moment arm).
ARM_HYD_ERR_SCALE = np.array([1e4, 1e4, 1e-6])


def pack_arm_body(arm: ArmParams, m_rod: tuple[float, float] = (0.0, 0.0)) -> NDArray[np.float64]:
    """The arm's part of the packed vector, shape ``(N_PARAMS_ARM,)``.

    Links, mounts and the cylinders' moving masses ``m_rod`` [kg] (and the joint error scales).

    The actuator slots are zero: enough for the rigid-body and mount kernels (mass matrix, bias
    forces, tip torque, mount geometry), which read only the arm's slots.
    """
    a = arm
    out = np.zeros(N_PARAMS_ARM)
    out[J_L1], out[J_L2], out[J_L1S2], out[J_S1], out[J_S2] = a.l1, a.l2, a.l1 * a.s2, a.s1, a.s2
    out[J_M00C] = a.J1 + a.J2 + (a.m2 + a.m_payload) * a.l1**2  # M11 = J1 + J2 + (m2 + m_p) l1^2 + ...
    out[J_J2], out[J_G] = a.J2, a.gravity
    out[J_MR1], out[J_MR2] = float(m_rod[0]), float(m_rod[1])
    for base, m in ((J_SA, a.shoulder), (J_EA, a.elbow)):
        out[base], out[base + 1], out[base + 2], out[base + 3] = m.a, m.b, m.offset, m.L_mid
    for i, m in enumerate(a.mounts):
        out[J_ERR + i] = 1e-6 / m.lever_mid
        out[J_ERR + 2 + i] = 1e-4 / m.lever_mid
    return out


def pack_arm(params: ArmPlantParams) -> NDArray[np.float64]:
    """Flatten an :class:`~ehagym.physics.coupled.ArmPlantParams` into the arm kernels' vector.

    Returns
    -------
    ndarray, shape (N_PARAMS_ARM,)
        The two actuators' :func:`pack` vectors followed by the arm's constants (link lengths,
        mass-matrix and gravity coefficients, rod masses, both mounts' ``a, b, offset, L_mid``)
        and the joint error scales of the error-controlled stepping (:func:`pack_arm_body`).
    """
    out = pack_arm_body(params.arm, params.m_rod)
    out[0:N_PARAMS] = pack(params.upper)
    out[N_PARAMS:_AO] = pack(params.fore)
    return out


def pack_arm_batch(params: ArmPlantParams | list | tuple, n: int) -> NDArray[np.float64]:
    """Packed arm parameters for a batch of ``n`` envs, shape ``(n, N_PARAMS_ARM)``."""
    if isinstance(params, list | tuple):
        if len(params) != n:
            raise ValueError(f"got {len(params)} parameter sets for a batch of {n}")
        return np.stack([pack_arm(p) for p in params])
    return np.tile(pack_arm(params), (n, 1))


@_njit()
def _mount(q: float, a: float, b: float, off: float) -> tuple[float, float, float]:
    """Triangle mount at joint angle ``q`` [rad]: ``(L, L', L'')`` [m, m/rad, m/rad^2].

    ``phi = q + offset``, ``L = sqrt(a^2 + b^2 + 2 a b sin(phi))`` (law of cosines),
    ``L' = a b cos(phi) / L`` (the moment arm), ``L'' = -(a b sin(phi) + L'^2) / L``.
    """
    phi = q + off
    ell = math.sqrt(a * a + b * b + 2.0 * a * b * math.sin(phi))
    lev = a * b * math.cos(phi) / ell
    curv = -(a * b * math.sin(phi) + lev * lev) / ell
    return ell, lev, curv


@_njit(inline=True)
def _tip_torque(q1: float, q2: float, fx: float, fy: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """Joint torques [N m] of a world-frame force ``(fx, fy)`` [N] on the payload, ``J^T f``."""
    q12 = q1 + q2
    return _tip_torque_t(math.sin(q1), math.cos(q1), math.sin(q12), math.cos(q12), fx, fy, P)


@_njit(inline=True)
def _tip_torque_t(s1: float, c1: float, s12: float, c12: float, fx: float, fy: float,
                  P: NDArray[np.float64]) -> tuple[float, float]:
    """:func:`_tip_torque` from ``sin``, ``cos`` of ``q1`` and of ``q1 + q2``."""
    l1 = P[J_L1]
    l2 = P[J_L2]
    ls12 = l2 * s12
    lc12 = l2 * c12
    return (-l1 * s1 - ls12) * fx + (l1 * c1 + lc12) * fy, -ls12 * fx + lc12 * fy


@_njit()
def _tip_jac(q1: float, q2: float, P: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """Tip Jacobian ``d(tip)/dq`` [m/rad] as ``(J00, J01, J10, J11)``."""
    l1 = P[J_L1]
    l2 = P[J_L2]
    q12 = q1 + q2
    s12 = l2 * math.sin(q12)
    c12 = l2 * math.cos(q12)
    return -l1 * math.sin(q1) - s12, -s12, l1 * math.cos(q1) + c12, c12


@_njit(inline=True)
def _arm_mass(q2: float, lev1: float, lev2: float, P: NDArray[np.float64]) -> tuple[float, float, float]:
    """Mass matrix entries ``(M11, M12, M22)`` [kg m^2] (``lev_i`` the mounts' moment arms)."""
    k = P[J_L1S2] * math.cos(q2)
    m00 = P[J_M00C] + 2.0 * k + P[J_MR1] * lev1 * lev1
    m01 = P[J_J2] + k
    m11 = P[J_J2] + P[J_MR2] * lev2 * lev2
    return m00, m01, m11


@_njit(inline=True)
def _arm_gravity(q1: float, q2: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """Gravity torques ``g(q)`` [N m]."""
    return _arm_gravity_t(math.cos(q1), math.cos(q1 + q2), P)


@_njit(inline=True)
def _arm_gravity_t(c1: float, c12: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """:func:`_arm_gravity` from ``cos(q1)`` and ``cos(q1 + q2)``."""
    g = P[J_G]
    return g * (P[J_S1] * c1 + P[J_S2] * c12), g * P[J_S2] * c12


@_njit(inline=True)
def _arm_bias(q1: float, q2: float, w1: float, w2: float, lev1: float, curv1: float, lev2: float,
              curv2: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """``C(q, q') q' + g(q)`` [N m] (``lev_i``, ``curv_i``: the mounts' ``L'`` and ``L''``)."""
    g0, g1 = _arm_gravity(q1, q2, P)
    return _arm_bias_hg(P[J_L1S2] * math.sin(q2), g0, g1, w1, w2, lev1, curv1, lev2, curv2, P)


@_njit(inline=True)
def _arm_bias_hg(h: float, g0: float, g1: float, w1: float, w2: float, lev1: float, curv1: float,
                 lev2: float, curv2: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """:func:`_arm_bias` from the Coriolis coefficient ``h = l1 s2 sin(q2)`` [kg m^2] and ``g(q)``."""
    b0 = g0 + (-h * (2.0 * w1 * w2 + w2 * w2) + P[J_MR1] * lev1 * curv1 * w1 * w1)
    b1 = g1 + (h * w1 * w1 + P[J_MR2] * lev2 * curv2 * w2 * w2)
    return b0, b1


@_njit()
def _solve2(m00: float, m01: float, m11: float, r0: float, r1: float) -> tuple[float, float]:
    """``M^-1 r`` for the symmetric 2x2 mass matrix (explicit inverse)."""
    det = m00 * m11 - m01 * m01
    return (m11 * r0 - m01 * r1) / det, (m00 * r1 - m01 * r0) / det


@_njit(inline=True)
def _arm_act(q: float, w: float, p_a: float, p_b: float, x_v: float, u: float, P: NDArray[np.float64],
             a: int) -> tuple[float, float, float, float, float, float, float]:
    """Actuator ``a`` (0 shoulder, 1 elbow) of the arm at its joint angle ``q`` and rate ``w``.

    Returns ``(L, L', L'', tau, dp_a/dt, dp_b/dt, dx_v/dt)``: the mount (:func:`_mount`), the
    joint torque ``tau = (f_cyl + f_stop) L'`` of the cylinder force (eq. (4) without ``K y`` and
    ``F_L``) and the chamber and spool rates of eq. (2), (3), (5) at ``y = L - L_mid``,
    ``y' = L' w``.
    """
    m = J_SA + 4 * a
    ell, lev, curv = _mount(q, P[m], P[m + 1], P[m + 2])
    y = ell - P[m + 3]
    yd = lev * w
    f_cyl, f_stop, dpa, dpb, dxv = _hyd(y, yd, p_a, p_b, x_v, u, P, a * N_PARAMS)
    return ell, lev, curv, (f_cyl + f_stop) * lev, dpa, dpb, dxv


@_njit(inline=True)
def _arm_body(q1: float, q2: float, w1: float, w2: float, fx: float, fy: float, lev1: float, curv1: float,
              t1: float, lev2: float, curv2: float, t2: float,
              P: NDArray[np.float64]) -> tuple[float, float, float, float, float, float]:
    """Rigid body: ``q'' = M^-1 (tau + J^T f_tip - C q' - g)`` with the actuator torques ``t1, t2``.

    Returns ``(q1'', q2'', M11, M12, M22, h)`` (``h = l1 s2 sin(q2)``, the Coriolis coefficient).
    """
    # each sine and cosine once (the tip torque and gravity share those of q1 and q1 + q2)
    q12 = q1 + q2
    c1 = math.cos(q1)
    c12 = math.cos(q12)
    tau0, tau1 = _tip_torque_t(math.sin(q1), c1, math.sin(q12), c12, fx, fy, P)
    tau0 += t1
    tau1 += t2
    m00, m01, m11 = _arm_mass(q2, lev1, lev2, P)
    h = P[J_L1S2] * math.sin(q2)
    g0, g1 = _arm_gravity_t(c1, c12, P)
    b0, b1 = _arm_bias_hg(h, g0, g1, w1, w2, lev1, curv1, lev2, curv2, P)
    acc0, acc1 = _solve2(m00, m01, m11, tau0 - b0, tau1 - b1)
    return acc0, acc1, m00, m01, m11, h


#: Intermediates of :func:`_arm_fk` kept for the Jacobian: both mounts' ``L, L', L''`` and
#: torques, the mass matrix ``M11, M12, M22`` and the Coriolis coefficient.
N_KEEP = 12


@_njit(inline=True)
def _arm_fk(x: NDArray[np.float64], lo: int, hi: int, u0: float, u1: float, fx: float, fy: float,
            P: NDArray[np.float64], out: NDArray[np.float64], keep: NDArray[np.float64]) -> None:
    """Coupled-plant right-hand side ``dx/dt`` into ``out (10,)``, its intermediates into ``keep``.

    Each cylinder's force (eq. (4) without ``K y`` and ``F_L``) drives its joint through the mount,
    ``tau_i = F_i L_i'``; its chambers and spool follow eq. (2), (3), (5); the rigid body gives
    ``q'' = M^-1 (tau + J^T f_tip - C q' - g)`` (:func:`_arm_act`, :func:`_arm_body`).
    ``keep (N_KEEP,)``: ``L, L', L'', tau`` of the shoulder, then of the elbow, then
    ``M11, M12, M22, h`` (the Jacobian reads them).

    Only the actuators ``lo <= a < hi`` are evaluated (``0, 2``: the whole plant); the others'
    entries of ``out`` and ``keep`` are read as they are. A joint-angle difference of the Jacobian
    moves one actuator, so it re-evaluates that one and the rigid body: the numbers a whole
    evaluation gives.
    """
    for a in range(lo, hi):
        (keep[4 * a], keep[4 * a + 1], keep[4 * a + 2], keep[4 * a + 3], out[4 + 3 * a], out[5 + 3 * a],
         out[6 + 3 * a]) = _arm_act(x[a], x[2 + a], x[4 + 3 * a], x[5 + 3 * a], x[6 + 3 * a],
                                    u0 if a == 0 else u1, P, a)
    out[2], out[3], keep[8], keep[9], keep[10], keep[11] = _arm_body(
        x[0], x[1], x[2], x[3], fx, fy, keep[1], keep[2], keep[3], keep[5], keep[6], keep[7], P)
    out[0] = x[2]
    out[1] = x[3]


@_njit(inline=True)
def _arm_jac(x: NDArray[np.float64], u0: float, u1: float, P: NDArray[np.float64], keep: NDArray[np.float64],
             J: NDArray[np.float64]) -> None:
    """Jacobian of the coupled plant into ``J (10, 10)`` but its two joint-angle columns.

    ``keep``: :func:`_arm_fk` at ``x``. Analytic in the joint rates, pressures and spools (every
    stiff coupling); the joint-angle columns (mount geometry, mass matrix, gravity: slow terms) are
    forward differences (:func:`_arm_fd_point`, :func:`_arm_fd_column`).
    """
    J[:, :] = 0.0
    J[0, 2] = 1.0
    J[1, 3] = 1.0
    w1, w2 = x[2], x[3]
    lev1, curv1, lev2, curv2 = keep[1], keep[2], keep[5], keep[6]
    mr1 = P[J_MR1]
    mr2 = P[J_MR2]
    m00, m01, m11 = keep[8], keep[9], keep[10]
    det = m00 * m11 - m01 * m01
    i00 = m11 / det
    i01 = -m01 / det
    i11 = m00 / det
    h = keep[11]
    # d(tau - bias)/d(w1, w2)
    dr00 = 0.0
    dr11 = 0.0
    for a in range(2):
        o = a * N_PARAMS
        lev = lev1 if a == 0 else lev2
        ell = keep[4 * a]
        y = ell - P[J_SLMID + 4 * a]
        yd = lev * x[2 + a]
        (df_dy, df_dyd, a_y, a_yd, a_pa, a_pb, a_xv,
         b_y, b_yd, b_pa, b_pb, b_xv, dxv) = _hyd_jac(y, yd, x[4 + 3 * a], x[5 + 3 * a], x[6 + 3 * a],
                                                     u0 if a == 0 else u1, P, o)
        ia = 4 + 3 * a
        # pressure rows: d/d(w_a) through yd = lev w_a; own pressures and spool
        J[ia, 2 + a] = a_yd * lev
        J[ia + 1, 2 + a] = b_yd * lev
        J[ia, ia], J[ia, ia + 1], J[ia, ia + 2] = a_pa, a_pb, a_xv
        J[ia + 1, ia], J[ia + 1, ia + 1], J[ia + 1, ia + 2] = b_pa, b_pb, b_xv
        J[ia + 2, ia + 2] = dxv
        # joint accelerations: d tau_a / d p = (A_a, -A_b) lev, d tau_a / d w_a = dF/dyd lev^2
        ga = P[o + I_AA] * lev
        gb = -P[o + I_AB] * lev
        ca = i00 if a == 0 else i01
        cb = i01 if a == 0 else i11
        J[2, ia], J[3, ia] = ca * ga, cb * ga
        J[2, ia + 1], J[3, ia + 1] = ca * gb, cb * gb
        if a == 0:
            dr00 = df_dyd * lev * lev
        else:
            dr11 = df_dyd * lev * lev
    dr00 -= -h * 2.0 * w2 + 2.0 * mr1 * lev1 * curv1 * w1
    dr01 = 0.0 - (-h * (2.0 * w1 + 2.0 * w2))
    dr10 = 0.0 - 2.0 * h * w1
    dr11 -= 2.0 * mr2 * lev2 * curv2 * w2
    J[2, 2] = i00 * dr00 + i01 * dr10
    J[3, 2] = i01 * dr00 + i11 * dr10
    J[2, 3] = i00 * dr01 + i01 * dr11
    J[3, 3] = i01 * dr01 + i11 * dr11


@_njit(inline=True)
def _arm_fd_point(y: NDArray[np.float64], c: int, keep0: NDArray[np.float64], z: NDArray[np.float64],
                  fz: NDArray[np.float64], f0: NDArray[np.float64], keep: NDArray[np.float64]) -> float:
    """Set up the forward difference in joint angle ``c`` at ``y``; return its step [rad].

    ``z = y`` with ``z[c]`` moved by the step; ``fz``, ``keep`` start from ``f0`` and ``keep0``
    (:func:`_arm_fk` at ``y``), so re-evaluating actuator ``c`` and the rigid body into them
    (``_arm_fk(z, c, c + 1, ...)``) completes ``f(z)``.
    """
    for i in range(10):
        z[i] = y[i]
        fz[i] = f0[i]
    for i in range(N_KEEP):
        keep[i] = keep0[i]
    d = 1.5e-8 * max(abs(y[c]), 1.0)
    z[c] = y[c] + d
    return d


@_njit(inline=True)
def _arm_fd_column(J: NDArray[np.float64], c: int, fz: NDArray[np.float64], f0: NDArray[np.float64],
                   d: float) -> None:
    """Column ``c`` of the Jacobian, ``(f(z) - f(y)) / d`` (:func:`_arm_fd_point`)."""
    for i in range(10):
        J[i, c] = (fz[i] - f0[i]) / d


@_njit()
def _arm_one(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
             P: NDArray[np.float64], dt: float, n_sub: int, tol: float, out: NDArray[np.float64]) -> int:
    """One control period of the coupled plant, inputs held; returns the steps attempted.

    ``tol > 0``: error-controlled RODAS4 (as :func:`_eha_ros`); otherwise ``n_sub`` RK4 sub-steps
    of ``dt / n_sub``. The new state goes into ``out[:10]``. With ``dt == 0`` no step is taken:
    ``out (110,)`` receives ``f(x)`` and then the Jacobian at ``x`` (row-major), the evaluations
    the first RODAS4 stage makes (:func:`arm_rhs`, :func:`arm_jac`).

    Both schemes and the probe share one call site of the right-hand side and one of the Jacobian
    (each inlined: the plant's equations compile once).
    """
    n = 10
    u0, u1, fx, fy = u[0], u[1], f_tip[0], f_tip[1]
    probe = dt == 0.0
    rk4 = not tol > 0.0 and not probe
    y = out
    for i in range(n):
        y[i] = x[i]
    fw, ch, piv = _ros_work(n)
    K = fw[0:_R_STAGES]  # RK4: its four slopes
    J = fw[_R_STAGES:_R_STAGES + n]
    G = fw[_R_STAGES + n:_R_STAGES + 2 * n]
    r = _R_STAGES + 2 * n
    f0, ys, fs, scale = fw[r], fw[r + 1], fw[r + 2], fw[r + 3]
    keep = ch[0]  # N_KEEP = 2 _R_STAGES entries; stage 0 has no c_0j
    keep0 = ch[_R_STAGES]  # keep at the fresh point, while the angle differences move it
    d = 0.0
    for i in range(4):
        scale[i] = P[J_ERR + i]
    for i in range(6):
        scale[4 + i] = ARM_HYD_ERR_SCALE[i % 3]
    t = 0.0
    h = dt / n_sub
    hh = 0.5 * h
    h6 = h / 6.0
    h_min = _H_MIN_FRAC * dt
    tries = 0
    fresh = True
    n_stages = 4 if rk4 else _R_STAGES
    while (tries < n_sub) if rk4 else (dt - t > h_min or (probe and fresh)):
        # the right-hand side always from ys into fs: RODAS4 at s = 0 the fresh f0 at y (ys = y),
        # then the stage points; RK4 its four stage points
        for s in range(n_stages):
            if rk4:
                if s == 0:
                    for i in range(n):
                        ys[i] = y[i]
                else:
                    c = h if s == 3 else hh
                    for i in range(n):
                        ys[i] = y[i] + c * K[s - 1, i]
            elif s > 0:
                _ros_stage_point(y, K, s, ys)
            elif fresh:
                for i in range(n):
                    ys[i] = y[i]
            if rk4 or s > 0 or fresh:
                # ev 0: the point; a fresh RODAS4 step then also evaluates the Jacobian's two
                # joint-angle differences (ev 1, 2: actuator ev - 1 and the rigid body again)
                lo = 0
                hi = 2
                ev = 0
                while True:
                    _arm_fk(ys, lo, hi, u0, u1, fx, fy, P, fs, keep)
                    if rk4 or s > 0:
                        break
                    if ev == 0:
                        for i in range(n):
                            f0[i] = fs[i]
                        for i in range(N_KEEP):
                            keep0[i] = keep[i]
                        _arm_jac(y, u0, u1, P, keep, J)
                    else:
                        _arm_fd_column(J, ev - 1, fs, f0, d)
                    if ev == 2:
                        break
                    d = _arm_fd_point(y, ev, keep0, ys, fs, f0, keep)
                    lo = ev
                    hi = ev + 1
                    ev += 1
            if rk4:
                for i in range(n):
                    K[s, i] = fs[i]
                continue
            if s == 0:
                fresh = False
                if probe:
                    break
                h = _ros_start(G, J, ch, piv, fs, f0, t, h, dt, h_min)
            _ros_stage_solve(fs, K, s, ch, G, piv)
        if probe:
            continue
        tries += 1
        if rk4:
            for i in range(n):
                y[i] = y[i] + h6 * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
            continue
        e = _ros_finish(y, K, scale, tol)
        t, h, fresh = _ros_control(y, K, ys, e, t, h, h_min)
    if probe:
        _ros_probe_out(f0, J, out)
    return tries


def arm_rhs(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
            P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched coupled-plant right-hand side: ``x (N, 10)``, ``u (N, 2)``, ``f_tip (N, 2)``, ``P (N, .)``.

    Each row is the first RODAS4 stage of :func:`_arm_one` with ``dt == 0``: the integrator's own
    evaluation and compiled code, called once per row (it also forms the Jacobian, about two
    right-hand sides more). C-contiguous float64 rows reuse the period kernel's compiled signature.
    """
    out = np.empty((x.shape[0], 10))
    probe = np.empty(110)
    for i in range(x.shape[0]):
        _arm_one(x[i], u[i], f_tip[i], P[i], 0.0, 1, 1.0, probe)
        out[i] = probe[:10]
    return out


def arm_jac(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
            P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Jacobian ``d(dx/dt)/dx`` of the coupled plant at one state, shape ``(10, 10)``.

    The Jacobian the integrator forms (:func:`_arm_one` with ``dt == 0``): analytic in the rates,
    pressures and spools, forward differences in the two joint angles.
    """
    probe = np.empty(110)
    _arm_one(x, u, f_tip, P, 0.0, 1, 1.0, probe)
    return probe[10:].reshape((10, 10))


@_njit()
def arm_step(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
             P: NDArray[np.float64], dt: float, n_sub: int, tol: float = 0.0) -> NDArray[np.float64]:
    """Advance the coupled plant by one control period ``dt`` [s], inputs held.

    Parameters
    ----------
    x : ndarray, shape (10,)
        State ``[q1, q2, q1', q2', p_a1, p_b1, x_v1, p_a2, p_b2, x_v2]`` (SI).
    u : ndarray, shape (2,)
        Valve voltages [V].
    f_tip : ndarray, shape (2,)
        World-frame force on the payload [N].
    P : ndarray, shape (N_PARAMS_ARM,)
        Packed parameters (:func:`pack_arm`).
    dt, n_sub, tol
        As in :func:`eha_step` (``tol == 0``: RK4 with ``n_sub`` sub-steps; ``tol > 0``:
        error-controlled RODAS4).

    Returns
    -------
    ndarray, shape (10,)
    """
    out = np.empty(10)
    _arm_one(x, u, f_tip, P, dt, n_sub, tol, out)
    return out


@_njit()
def _arm_batch_serial(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                      P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = np.empty((x.shape[0], 10))
    for i in range(x.shape[0]):
        _arm_one(x[i], u[i], f_tip[i], P[i], dt, n_sub, tol, out[i])
    return out


@_njit(parallel=True)
def _arm_batch_parallel(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                        P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = np.empty((x.shape[0], 10))
    for i in prange(x.shape[0]):
        _arm_one(x[i], u[i], f_tip[i], P[i], dt, n_sub, tol, out[i])
    return out


def arm_step_batch(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                   P: NDArray[np.float64], dt: float, n_sub: int, tol: float = 0.0,
                   parallel: bool | None = None) -> NDArray[np.float64]:
    """Advance a batch of coupled plants by one control period.

    ``x (N, 10)``, ``u (N, 2)``, ``f_tip (N, 2)``, ``P (N, N_PARAMS_ARM)`` (C-contiguous float64);
    ``dt``, ``n_sub``, ``tol`` as in :func:`arm_step`, ``parallel`` as in :func:`eha_step_batch`.
    Returns the new states ``(N, 10)``.
    """
    if parallel is None:
        parallel = x.shape[0] >= PARALLEL_MIN
    kernel = _arm_batch_parallel if parallel else _arm_batch_serial
    return kernel(x, u, f_tip, P, float(dt), int(n_sub), float(tol))


# ---- elementwise array kernels (the array-level API of eha.py, arm.py and coupled.py) -------------
# Inputs are flat, equally long float64 arrays (the callers broadcast and ravel); ``P`` is one packed
# parameter vector. Each loop calls the scalar kernels above: no arithmetic of its own.
@_njit()
def v_rsqrt(dp: NDArray[np.float64], dp_cr: float) -> NDArray[np.float64]:
    """:func:`_rsqrt` elementwise."""
    out = np.empty(dp.shape[0])
    for i in range(dp.shape[0]):
        out[i] = _rsqrt(dp[i], dp_cr)
    return out


@_njit()
def v_valve(x_v: NDArray[np.float64], p_a: NDArray[np.float64], p_b: NDArray[np.float64],
            P: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_valve` elementwise: ``(Q_a, Q_b)``."""
    n = x_v.shape[0]
    qa = np.empty(n)
    qb = np.empty(n)
    for i in range(n):
        qa[i], qb[i] = _valve(x_v[i], p_a[i], p_b[i], P, 0)
    return qa, qb


@_njit()
def v_volumes(y: NDArray[np.float64],
              P: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_volumes` elementwise."""
    va = np.empty(y.shape[0])
    vb = np.empty(y.shape[0])
    for i in range(y.shape[0]):
        va[i], vb[i] = _volumes(y[i], P, 0)
    return va, vb


@_njit()
def v_beta(p: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_beta` elementwise."""
    out = np.empty(p.shape[0])
    for i in range(p.shape[0]):
        out[i] = _beta(p[i], P, 0)
    return out


@_njit()
def v_stop(y: NDArray[np.float64], ydot: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_stop` elementwise."""
    out = np.empty(y.shape[0])
    for i in range(y.shape[0]):
        out[i] = _stop(y[i], ydot[i], P, 0)
    return out


@_njit()
def v_cyl(p_a: NDArray[np.float64], p_b: NDArray[np.float64], ydot: NDArray[np.float64],
          P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_cyl` elementwise."""
    out = np.empty(p_a.shape[0])
    for i in range(p_a.shape[0]):
        out[i] = _cyl(p_a[i], p_b[i], ydot[i], P, 0)
    return out


@_njit()
def v_spool(x_v: NDArray[np.float64], u: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_spool` elementwise."""
    out = np.empty(x_v.shape[0])
    for i in range(x_v.shape[0]):
        out[i] = _spool(x_v[i], u[i], P, 0)
    return out


@_njit()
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


@_njit()
def v_eha_rhs(x: NDArray[np.float64], u: NDArray[np.float64], f_load: NDArray[np.float64],
              P: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_eha_f` over ``x (n, 5)``, ``u (n,)``, ``f_load (n,)`` with one parameter vector."""
    n = x.shape[0]
    out = np.empty((n, 5))
    for i in range(n):
        r = _eha_f(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], u[i], f_load[i], P)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4] = r
    return out


@_njit()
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


@_njit()
def v_arm_mass(q1: NDArray[np.float64], q2: NDArray[np.float64],
               P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mass matrices ``(n, 2, 2)`` from :func:`_arm_mass` (``P`` from :func:`pack_arm_body`)."""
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


@_njit()
def v_arm_gravity(q1: NDArray[np.float64], q2: NDArray[np.float64],
                  P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Gravity torques ``(n, 2)`` from :func:`_arm_gravity`."""
    n = q1.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        out[i, 0], out[i, 1] = _arm_gravity(q1[i], q2[i], P)
    return out


@_njit()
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


@_njit()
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


@_njit()
def v_tip_torque(q1: NDArray[np.float64], q2: NDArray[np.float64], fx: NDArray[np.float64],
                 fy: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """``J^T f`` ``(n, 2)`` from :func:`_tip_torque`."""
    n = q1.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        out[i, 0], out[i, 1] = _tip_torque(q1[i], q2[i], fx[i], fy[i], P)
    return out


@_njit()
def v_tip_jac(q1: NDArray[np.float64], q2: NDArray[np.float64],
              P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tip Jacobians ``(n, 2, 2)`` from :func:`_tip_jac`."""
    n = q1.shape[0]
    out = np.empty((n, 2, 2))
    for i in range(n):
        out[i, 0, 0], out[i, 0, 1], out[i, 1, 0], out[i, 1, 1] = _tip_jac(q1[i], q2[i], P)
    return out


# ---- steady state: the flow-balanced chamber pressures of a moving piston ---------------------------
@_njit()
def _sgn(x: float) -> float:
    """``numpy.sign`` of a float (NaN stays NaN)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x  # 0.0, -0.0 or NaN


@_njit()
def _fb_parts(p_a: float, force: float, yd: float, P: NDArray[np.float64]) -> tuple[float, float, float]:
    """``p_b`` from the force balance and the two chambers' flow demands ``A y' + Q_leak``."""
    p_b = (P[I_AA] * p_a - force) / P[I_AB]
    leak = P[I_CTL] * (p_a - p_b)
    return p_b, P[I_AA] * yd + leak, P[I_AB] * yd + leak


@_njit()
def _fb_spool(p_a: float, dem_a: float, P: NDArray[np.float64]) -> float:
    """Spool opening whose cap-side metering flow equals the demand ``dem_a``."""
    drop = P[I_PS] - p_a if dem_a >= 0.0 else p_a - P[I_PR]
    return dem_a / (P[I_KQ] * _rsqrt(drop, P[I_DPCR]))


@_njit()
def _fb_resid(p_a: float, force: float, yd: float, P: NDArray[np.float64]) -> float:
    p_b, dem_a, dem_b = _fb_parts(p_a, force, yd, P)
    return _valve(_fb_spool(p_a, dem_a, P), p_a, p_b, P, 0)[1] - dem_b


@_njit()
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


@_njit()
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
