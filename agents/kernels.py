"""Shared pieces of the compiled control laws: the numba decorator and the observation decoding.

Every law of :mod:`agents` is one ``numba`` kernel over per-env state arrays, called once per
``predict`` for a whole batch of observations (:class:`agents.law.MultiActuatorController`)::

    kernel(obs, envs, starts, P, S, S0, out, sig)

* ``obs`` ``(k, n_actuators * N_FIELDS)`` float32: observations in the layout's scaling
  (:mod:`ehagym.envs.layout`), one row per env of ``envs`` ``(k,)`` int64;
* ``starts`` ``(k,)`` bool: reset that env's state (``S[env] = S0[env]``) before its step;
* ``P`` ``(n_envs, n_actuators, n_p)`` float64: the per-env, per-actuator constants of the law
  (built once from the config and the nominal parameters; envs with different gains, e.g. the
  trials of a tuning batch, share one call);
* ``S`` ``(n_envs, n_actuators, n_s)`` float64: the per-env, per-actuator law state, advanced in
  place; ``S0`` ``(n_envs, n_actuators, n_s)``: its initial value per env;
* ``out`` ``(k, n_actuators)`` float32: ``u / u_max`` clipped to ``[-1, 1]``;
* ``sig`` ``(k, n_actuators, n_signals)`` float64: the law's internal signals of the step.

Every law's kernel has the same shape: for each row, :func:`begin_row` (the env, its state reset
at an episode start); for each actuator, :func:`measurements` (its fields in SI) into the law's
one-actuator step ``law(m, P[i, j], S[i, j], sig[r, j]) -> u`` [V], and :func:`normalized` into
``out``. The kernel itself is written out per law (a kernel taking the law as an argument or a
closure cannot be cached by numba), six lines::

    m = np.empty(NF)
    for r in range(envs.shape[0]):
        i = begin_row(envs, starts, S, S0, r)
        for j in range(P.shape[1]):
            u = law(measurements(obs, r, j, m), P[i, j], S[i, j], sig[r, j])
            out[r, j] = normalized(u, P[i, j, UMAX])

The kernels are compiled with ``fastmath=False`` (IEEE arithmetic in the order written), so they
give the same numbers as the same law written in Python floats (``tests/reference_laws``).
With ``NUMBA_DISABLE_JIT=1`` they run as plain Python on the same arrays.
"""

from __future__ import annotations

import math

import numba as _nb
import numpy as np

from ehagym.envs import layout

__all__ = ["NF", "SCALE", "begin_row", "measurements", "njit", "normalized", "pmax", "pmin"]

#: Fields per actuator in the observation.
NF = layout.N_FIELDS
#: Observation scaling to SI (frozen into the kernels as a constant).
SCALE = np.asarray(layout.SCALE, dtype=np.float64).copy()


def njit(f):  # noqa: ANN001, ANN201 - decorator
    """``numba.njit(cache=True, fastmath=False)``."""
    return _nb.njit(cache=True, fastmath=False, error_model="python")(f)


@njit
def pmax(a: float, b: float) -> float:
    """Python's ``max(a, b)`` for floats (``b`` only if ``b > a``; NaN handling included)."""
    return b if b > a else a


@njit
def pmin(a: float, b: float) -> float:
    """Python's ``min(a, b)`` for floats (``b`` only if ``b < a``)."""
    return b if b < a else a


@njit
def begin_row(envs, starts, S, S0, r):  # noqa: ANN001, ANN201 - kernel arrays
    """The env of row ``r``, its law state reset to ``S0`` when the row starts an episode."""
    i = envs[r]
    if starts[r]:
        S[i, :, :] = S0[i]
    return i


@njit
def measurements(obs, r, j, m):  # noqa: ANN001, ANN201 - kernel arrays
    """The fields of actuator ``j`` in row ``r`` of ``obs``, in SI, written into ``m`` (returned)."""
    for k in range(NF):
        m[k] = np.float64(obs[r, j * NF + k]) * SCALE[k]
    return m


@njit
def normalized(u, u_max):  # noqa: ANN001, ANN201
    """The action ``u / u_max`` clipped to ``[-1, 1]``."""
    v = u / u_max
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)


# ---- the strict-feedback model, eq. (7), in the controller's units --------------------------------
# Layout of the model constants (agents.blocks.strict_feedback_constants), the first entries of the
# P row of QLF-DOB and BLF-DSC.
(SF_LS, SF_PS, SF_KM, SF_INV_M, SF_G2, SF_V, SF_AA, SF_AB, SF_V0A, SF_V0B, SF_VMIN_A, SF_VMIN_B, SF_PS_SI,
 SF_PR_SI, SF_K, SF_VB2, SF_FLOOR, SF_G4, SF_INV_TSV) = range(19)
#: Number of model constants.
N_SF = 19


@njit
def volumes(sf, x1):  # noqa: ANN001, ANN201
    """Chamber volumes ``V_0a + A_a y``, ``V_0b - A_b y`` [m^3], each kept above 5 % of ``V_0``."""
    y = x1 / sf[SF_LS]
    return pmax(sf[SF_V0A] + sf[SF_AA] * y, sf[SF_VMIN_A]), pmax(sf[SF_V0B] - sf[SF_AB] * y, sf[SF_VMIN_B])


@njit
def f31(sf, x1, x2):  # noqa: ANN001, ANN201
    """``f_31 = -(h_1 A_a + h_2 A_b v) x_2 / beta_e`` [P/(s Pa)]."""
    va, vb = volumes(sf, x1)
    return -sf[SF_PS] * (sf[SF_AA] / va + sf[SF_V] * sf[SF_AB] / vb) * x2 / sf[SF_LS]


@njit
def f32(sf, x1, x3, x4):  # noqa: ANN001, ANN201
    """``f_32 = -(x_3 - x_4)(h_1 + v h_2) / beta_e`` [P/m^3]."""
    va, vb = volumes(sf, x1)
    return -(x3 - x4) * (1.0 / va + sf[SF_VB2] / vb)


@njit
def roots(sf, x3, x4):  # noqa: ANN001, ANN201
    """The floored square roots of ``g_3``: ``p_s - p_a``, ``p_b - p_r``, ``p_a - p_r``, ``p_s - p_b``."""
    pa, pb, fl = x3 / sf[SF_PS], x4 / sf[SF_PS], sf[SF_FLOOR]
    ps, pr = sf[SF_PS_SI], sf[SF_PR_SI]
    return (math.sqrt(pmax(ps - pa, fl)), math.sqrt(pmax(pb - pr, fl)),
            math.sqrt(pmax(pa - pr, fl)), math.sqrt(pmax(ps - pb, fl)))


@njit
def g3(sf, x1, x3, x4, x5):  # noqa: ANN001, ANN201
    """``g_3`` of eq. (7) with the smoothed sign of Remark 3, always > 0."""
    va, vb = volumes(sf, x1)
    t = math.tanh(sf[SF_K] * x5)
    s1, s2 = 0.5 * (1.0 + t), 0.5 * (1.0 - t)
    r1, r2, r3, r4 = roots(sf, x3, x4)
    v = sf[SF_V]
    return sf[SF_PS] / sf[SF_LS] * (s1 * (r1 / va + v * r2 / vb) + s2 * (r3 / va + v * r4 / vb))


@njit
def pressure_terms(sf, x1, x2, x3, x4, x5):  # noqa: ANN001, ANN201
    """``(f31, f32, g3)`` in one pass (the chamber volumes computed once)."""
    LS, PS = sf[SF_LS], sf[SF_PS]
    y = x1 / LS
    va = sf[SF_V0A] + sf[SF_AA] * y
    vb = sf[SF_V0B] - sf[SF_AB] * y
    va = va if va > sf[SF_VMIN_A] else sf[SF_VMIN_A]
    vb = vb if vb > sf[SF_VMIN_B] else sf[SF_VMIN_B]
    v = sf[SF_V]
    a31 = -PS * (sf[SF_AA] / va + v * sf[SF_AB] / vb) * x2 / LS
    a32 = -(x3 - x4) * (1.0 / va + sf[SF_VB2] / vb)
    t = math.tanh(sf[SF_K] * x5)
    pa, pb, fl = x3 / PS, x4 / PS, sf[SF_FLOOR]
    ps, pr = sf[SF_PS_SI], sf[SF_PR_SI]
    d1, d2, d3, d4 = ps - pa, pb - pr, pa - pr, ps - pb
    r1 = math.sqrt(d1 if d1 > fl else fl)
    r2 = math.sqrt(d2 if d2 > fl else fl)
    r3 = math.sqrt(d3 if d3 > fl else fl)
    r4 = math.sqrt(d4 if d4 > fl else fl)
    a3 = PS / LS * 0.5 * ((1.0 + t) * (r1 / va + v * r2 / vb) + (1.0 - t) * (r3 / va + v * r4 / vb))
    return a31, a32, a3


@njit
def chamber_rates(sf, x1, x2, x3, x4, x5, th2, th3, th4):  # noqa: ANN001, ANN201
    """Model ``(dx3/dt, dx4/dt)`` [P/s] of eq. (6) with the smoothed sign; ``th2..th4`` of theta (SI)."""
    va, vb = volumes(sf, x1)
    t = math.tanh(sf[SF_K] * x5)
    s1, s2 = 0.5 * (1.0 + t), 0.5 * (1.0 - t)
    r1, r2, r3, r4 = roots(sf, x3, x4)
    LS, PS = sf[SF_LS], sf[SF_PS]
    beta = th2
    y_dot = x2 / LS
    xv = x5 / LS
    leak = th3 / beta * (x3 - x4) / PS  # C_tl (p_a - p_b) [m^3/s]
    kq = th4 / beta
    qa = kq * xv * (s1 * r1 + s2 * r3)
    qb = kq * xv * (s1 * r2 + s2 * r4)
    dpa = beta / va * (qa - sf[SF_AA] * y_dot - leak)
    dpb = beta / vb * (sf[SF_AB] * y_dot + leak - qb)
    return dpa * PS, dpb * PS


@njit
def df31(sf, x1, x2, x1dot, x2dot):  # noqa: ANN001, ANN201
    """Time derivative of ``f_31`` along ``(x1dot, x2dot)``."""
    va, vb = volumes(sf, x1)
    Aa, Ab, v, LS, PS = sf[SF_AA], sf[SF_AB], sf[SF_V], sf[SF_LS], sf[SF_PS]
    h = Aa / va + v * Ab / vb
    dh = (-Aa * Aa / (va * va) + v * Ab * Ab / (vb * vb)) / LS
    return -PS / LS * (dh * x1dot * x2 + h * x2dot)


@njit
def df32(sf, x1, x3, x4, x1dot, x3dot, x4dot):  # noqa: ANN001, ANN201
    """Time derivative of ``f_32`` along the given state rates."""
    va, vb = volumes(sf, x1)
    vb2 = sf[SF_VB2]
    j = 1.0 / va + vb2 / vb
    dj = (-sf[SF_AA] / (va * va) + vb2 * sf[SF_AB] / (vb * vb)) / sf[SF_LS]
    return -(x3dot - x4dot) * j - (x3 - x4) * dj * x1dot


@njit
def dg3(sf, x1, x3, x4, x5, x1dot, x3dot, x4dot, x5dot):  # noqa: ANN001, ANN201
    """Time derivative of ``g_3`` along the given state rates (floors have zero slope)."""
    va, vb = volumes(sf, x1)
    k = sf[SF_K]
    t = math.tanh(k * x5)
    s1, s2 = 0.5 * (1.0 + t), 0.5 * (1.0 - t)
    ds1 = 0.5 * k * (1.0 - t * t) * x5dot
    r1, r2, r3, r4 = roots(sf, x3, x4)
    PS, LS, fl = sf[SF_PS], sf[SF_LS], sf[SF_FLOOR]
    ps, pr = sf[SF_PS_SI], sf[SF_PR_SI]
    pa, pb = x3 / PS, x4 / PS
    # d sqrt(q)/dt = qdot / (2 sqrt(q)), zero where the floor is active
    dpa, dpb = x3dot / PS, x4dot / PS
    d1 = -dpa / (2.0 * r1) if ps - pa > fl else 0.0
    d2 = dpb / (2.0 * r2) if pb - pr > fl else 0.0
    d3 = dpa / (2.0 * r3) if pa - pr > fl else 0.0
    d4 = -dpb / (2.0 * r4) if ps - pb > fl else 0.0
    v = sf[SF_V]
    dva, dvb = sf[SF_AA] * x1dot / LS, -sf[SF_AB] * x1dot / LS
    a = r1 / va + v * r2 / vb
    b = r3 / va + v * r4 / vb
    da = d1 / va - r1 * dva / (va * va) + v * (d2 / vb - r2 * dvb / (vb * vb))
    db = d3 / va - r3 * dva / (va * va) + v * (d4 / vb - r4 * dvb / (vb * vb))
    return PS / LS * (ds1 * a + s1 * da - ds1 * b + s2 * db)


# ---- law blocks: observer (8)-(9), projection (15)-(16), dynamic surface (14), barriers ------------
@njit
def observer_update(s, i_set, i_xi, i_dhat, L, dt, at_rest, x2, a_known, hold):  # noqa: ANN001, ANN201
    """The disturbance observer of ``agents.blocks`` on the state ``s`` (entries ``i_set, i_xi, i_dhat``).

    ``d_hat = L (x2 - xi)``, then ``xi += dt (a_known + d_hat)``; the first call starts from
    ``xi = x2`` (``+ a_known / L`` at rest); ``hold`` re-anchors ``xi`` so that ``d_hat`` is kept.
    """
    if s[i_set] == 0.0:
        s[i_xi] = x2 + (a_known / L if at_rest and L > 0.0 else 0.0)
        s[i_set] = 1.0
    elif hold and L > 0.0:
        s[i_xi] = x2 - s[i_dhat] / L
    s[i_dhat] = L * (x2 - s[i_xi])
    s[i_xi] += dt * (a_known + s[i_dhat])
    return s[i_dhat]


@njit
def projected_update(theta, rate, lo, hi, dt):  # noqa: ANN001, ANN201
    """One forward-Euler step of the projected adaptive law: ``clip(theta + dt Proj(rate), lo, hi)``."""
    if theta >= hi and rate > 0.0:
        r = 0.0
    elif theta <= lo and rate < 0.0:
        r = 0.0
    else:
        r = rate
    return pmin(pmax(theta + dt * r, lo), hi)


@njit
def surface_update(s, i_set, i_alpha, i_bprev, e, b0, b1, tau, beta):  # noqa: ANN001, ANN201
    """Dynamic surface (14) on the state ``s``: return ``(alpha, S = alpha - beta, alpha_dot)``."""
    if s[i_set] == 0.0:
        s[i_alpha] = beta
        s[i_set] = 1.0
    else:
        s[i_alpha] = e * s[i_alpha] + b0 * beta + b1 * s[i_bprev]
    s[i_bprev] = beta
    d = s[i_alpha] - beta
    return s[i_alpha], d, -d / tau


@njit
def reg_inv(z, eps):  # noqa: ANN001, ANN201
    """Bounded stand-in for ``1 / z``: ``z / (z^2 + eps^2)``."""
    return z / (z * z + eps * eps)


@njit
def blf_sym(z, k, floor):  # noqa: ANN001, ANN201
    """``k^2 - z^2`` of the symmetric BLF, kept ``>= floor k^2``."""
    k2 = k * k
    return pmax(k2 - z * z, floor * k2)


@njit
def blf_asym(z, k_a, k_b, floor):  # noqa: ANN001, ANN201
    """Asymmetric BLF on ``(-k_a, k_b)``: ``(k^2 - z^2 floored, k^2)`` with ``k = k_b`` if ``z > 0``."""
    k = k_b if z > 0.0 else k_a
    k2 = k * k
    return pmax(k2 - z * z, floor * k2), k2


@njit
def consistent_theta3(th, r0, r1, r2, g0, g1, g2, lo, hi):  # noqa: ANN001, ANN201
    """Three estimates ``th`` (in place) moved within ``[lo, hi]`` so that ``r . th = 0`` where possible.

    The projected normalized-gradient steps of ``agents.blocks`` (metric ``diag(g)``, 8 passes).
    """
    r = (r0, r1, r2)
    g = (g0, g1, g2)
    free = np.ones(3, dtype=np.bool_)
    for _ in range(8):
        acc = 0.0
        for i in range(3):
            acc += r[i] * th[i]
        err = 0.0 - acc
        den = 0.0
        for i in range(3):
            if free[i]:
                den += g[i] * r[i] * r[i]
        if den <= 0.0 or err == 0.0:
            break
        for i in range(3):
            if free[i]:
                t = th[i] + err * g[i] * r[i] / den
                if t <= lo[i] or t >= hi[i]:
                    free[i] = False
                th[i] = pmin(pmax(t, lo[i]), hi[i])
