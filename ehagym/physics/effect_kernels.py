"""The real-bench effects of the coupled arm plant as compiled kernels on plain arrays.

Three effects, each off unless its flag in the packed vector is set (filled by
:func:`ehagym.physics.effects.pack_effects`; the physics and its sources are in
:mod:`ehagym.physics.effects` and ``docs/physics.md``):

- seal friction of each cylinder, Coulomb + Stribeck, smoothed near zero velocity,
  ``F_f(v) = (F_c + (F_s - F_c) exp(-(v / v_s)^2)) tanh(v / v_eps)`` opposing the piston velocity;
- second-order spools, ``x_v' = v_v``, ``v_v' = w^2 (K_sv u_c - x_v) - 2 zeta w v_v`` (one
  more state per actuator, the spool velocity);
- a finite supply shared by both valves: one state ``p_sup`` with
  ``p_sup' = (Q_pump - Q_draw,1 - Q_draw,2 - Q_relief) / C(p_sup)``.

The block sits after the arm's constants in the packed vector of
:mod:`ehagym.physics.arm_kernels` at the indices ``E_*`` below; all zeros is the plant without
effects. Extra states follow the ten of the arm: the spool velocities (upper, fore) when the
spools are second order, then ``p_sup`` when the supply is finite.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ehagym.physics.eha_kernels import (
    BETA_FLOOR,
    I_AA,
    I_AB,
    I_BETA,
    I_DPCR,
    I_KQ,
    I_KSV,
    I_PCAV,
    I_PVAP,
    I_UMAX,
    I_V0A,
    I_V0B,
    I_XVMAX,
    N_PARAMS,
    _rsqrt,
    _rsqrt_d,
)
from ehagym.physics.jit import njit

__all__ = ["EFFECT_ERR_SCALE", "E0", "N_EFFECTS", "P_ATM", "RELIEF_WIDTH", "check_state", "effects_on",
           "n_extra_packed", "state_size"]

#: Start of the effects block: after both actuators' blocks and the arm's 22 constants.
E0 = 2 * N_PARAMS + 22
# friction: flag, Coulomb force [N], breakaway force [N], Stribeck velocity [m/s], tanh width [m/s]
E_FRIC, E_FC, E_FS, E_VS, E_VEPS = range(E0, E0 + 5)
# spool: flag, natural frequency [rad/s], damping ratio [-]
E_SPOOL, E_W, E_ZETA = range(E0 + 5, E0 + 8)
# supply: flag, pump flow [m^3/s], oil capacitance V/beta [m^3/Pa], gas volume at p_s [m^3],
# absolute pressure of that gas volume [Pa], relief cracking pressure (gauge) [Pa], relief gain
# [m^3/(s Pa)]
E_SUP, E_QP, E_COIL, E_VACC, E_PABS0, E_PRELIEF, E_KREL = range(E0 + 8, E0 + 15)
#: Length of the effects block.
N_EFFECTS = 15
#: Atmospheric pressure [Pa] (absolute pressure of the accumulator's gas = gauge + this).
P_ATM = 1.01325e5
#: Smallest absolute gas pressure of the accumulator's capacitance [Pa] (keeps it finite).
P_ABS_FLOOR = 1e4
#: Width of the relief valve's smoothed opening [Pa]: ``0.5 (d + sqrt(d^2 + w^2))`` of the overshoot.
RELIEF_WIDTH = 1e4
#: Error scales of the extra states [m/s, Pa]: spool velocity (1 um per ms), supply pressure (0.1 bar).
EFFECT_ERR_SCALE = np.array([1e-3, 1e4])

#: States of the plant with second-order spools and the finite supply (13): each spool's pair
#: ``(x_v, v_v)``, whose rates read the pair and the command only, and the other states.
SPOOL_PAIRS = np.array([[6, 10], [9, 11]], dtype=np.int64)
COUPLED_FULL = np.array([0, 1, 2, 3, 4, 5, 7, 8, 12], dtype=np.int64)


@njit(inline=True)
def n_extra_packed(P: NDArray[np.float64]) -> int:
    """Extra states of the packed plant ``P``: 2 (second-order spools) + 1 (finite supply)."""
    return (2 if P[E_SPOOL] > 0.0 else 0) + (1 if P[E_SUP] > 0.0 else 0)


# Each effect has a scalar form (``*_s``: the arithmetic, on parameter values) and an array form
# reading the packed vector, inlined into the period kernel: a call that passes an array costs an
# atomic reference-count update (see eha_kernels).
@njit(inline=True)
def _fric(v: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """:func:`_fric_s` with the packed parameters."""
    return _fric_s(v, P[E_FC], P[E_FS], P[E_VS], P[E_VEPS])


#: Margin of :func:`_fric_s`'s test before its divisions: ``|v| > 6 v_s (1 + 1e-7)`` implies
#: ``|v / v_s| > 6`` whatever the rounding of either side.
_PAST = 1.0 + 1e-7


@njit()
def _fric_s(v: float, fc: float, f_s: float, vs: float, veps: float) -> tuple[float, float]:
    """Seal friction ``F_f`` [N] at piston velocity ``v`` [m/s] and its slope ``dF_f/dv`` [N s/m].

    ``F_f = (F_c + (F_s - F_c) exp(-(v/v_s)^2)) tanh(v/v_eps)``; it is subtracted from the
    cylinder force (it opposes the motion). Past ``|v| > 6 v_s`` the Stribeck term (below
    ``2.4e-16 (F_s - F_c)``) and past ``|v| > 20 v_eps`` the ``tanh``'s distance from ``+-1``
    (below ``1e-17``) are not evaluated: the plant moves at such speeds most of the time.
    Speeds clearly past both bounds (by a factor ``1 + 1e-7``, far above the rounding of the
    products) take that answer before the two divisions: the same answer, sooner.
    """
    av = abs(v)
    if av > _PAST * 6.0 * vs and av > _PAST * 20.0 * veps:
        return fc if v > 0.0 else -fc, 0.0
    ds = f_s - fc
    r = v / vs
    s = v / veps
    if abs(r) > 6.0 and abs(s) > 20.0:
        return fc if v > 0.0 else -fc, 0.0
    ex = math.exp(-r * r) if abs(r) <= 6.0 else 0.0
    th = math.tanh(s) if abs(s) <= 20.0 else (1.0 if v > 0.0 else -1.0)
    mag = fc + ds * ex
    return mag * th, ds * ex * (-2.0 * r / vs) * th + mag * (1.0 - th * th) / veps


@njit(inline=True)
def _spool2(x_v: float, v_v: float, u: float, P: NDArray[np.float64], o: int) -> tuple[float, float, float]:
    """:func:`_spool2_s` with the packed parameters of actuator block ``o``."""
    return _spool2_s(x_v, v_v, u, P[o + I_UMAX], P[o + I_XVMAX], P[o + I_KSV], P[E_W], P[E_ZETA])


@njit()
def _spool2_s(x_v: float, v_v: float, u: float, umax: float, x_vmax: float, k_sv: float, w: float,
              zeta: float) -> tuple[float, float, float]:
    """Second-order spool of actuator block ``o``: ``(dx_v/dt, dv_v/dt, d(dx_v/dt)/dv_v)``.

    ``x_v' = v_v`` but zero at a travel stop while moving outward (eq. (5)'s saturation);
    ``v_v' = w^2 (K_sv u_c - x_v) - 2 zeta w v_v`` with ``u_c`` the input clipped to ``+-u_max``.
    """
    uc = min(max(u, -umax), umax)
    acc = w * w * (k_sv * uc - x_v) - 2.0 * zeta * w * v_v
    if (x_v >= x_vmax and v_v > 0.0) or (x_v <= -x_vmax and v_v < 0.0):
        return 0.0, acc, 0.0
    return v_v, acc, 1.0


@njit(inline=True)
def _draw(y: float, x_v: float, p_a: float, p_b: float, p_sup: float, P: NDArray[np.float64],
          o: int) -> tuple[float, float, float, float, float, float, float]:
    """:func:`_draw_s` with the packed parameters of actuator block ``o``."""
    p_vap = P[o + I_PVAP]
    return _draw_s(x_v, p_a, p_b, p_sup, P[o + I_XVMAX], P[o + I_KQ], P[o + I_DPCR], P[o + I_BETA], p_vap,
                   P[o + I_PCAV] - p_vap, P[o + I_V0A] + P[o + I_AA] * y, P[o + I_V0B] - P[o + I_AB] * y)


@njit()
def _draw_s(x_v: float, p_a: float, p_b: float, p_sup: float, x_vmax: float, kq: float, dp_cr: float,
            beta: float, p_vap: float, span: float, v_a: float,
            v_b: float) -> tuple[float, float, float, float, float, float, float]:
    """Supply-port flow of actuator block ``o`` and its derivatives (the valve of eq. (2)).

    Returns ``(Q_draw, dQ/dp_a, dQ/dp_b, dQ/dx_v, dQ/dp_sup, dp_a'/dp_sup, dp_b'/dp_sup)``:
    the flow [m^3/s] out of the supply (``Q_a`` for ``x_v > 0``, ``-Q_b`` for ``x_v < 0``) and
    the chambers' pressure-rate slopes in ``p_sup`` (eq. (3) with the cavitation floor; ``span``
    is ``p_cav - p_vap``, ``v_a``, ``v_b`` the chamber volumes).
    """
    xc = min(max(x_v, -x_vmax), x_vmax)
    inside = -x_vmax < x_v < x_vmax
    if xc >= 0.0:
        r = _rsqrt(p_sup - p_a, dp_cr)
        g = kq * xc * _rsqrt_d(p_sup - p_a, dp_cr)
        ka = beta * min(max((p_a - p_vap) / span, BETA_FLOOR), 1.0) / v_a
        return kq * (xc * r), -g, 0.0, kq * r if inside else 0.0, g, ka * g, 0.0
    r = _rsqrt(p_sup - p_b, dp_cr)
    g = kq * xc * _rsqrt_d(p_sup - p_b, dp_cr)
    kb = beta * min(max((p_b - p_vap) / span, BETA_FLOOR), 1.0) / v_b
    return -kq * (xc * r), 0.0, g, -kq * r if inside else 0.0, -g, 0.0, -kb * g


@njit(inline=True)
def _supply(p_sup: float, q_draw: float, P: NDArray[np.float64]) -> tuple[float, float, float]:
    """:func:`_supply_s` with the packed parameters."""
    return _supply_s(p_sup, q_draw, P[E_QP], P[E_COIL], P[E_VACC] * P[E_PABS0], P[E_PRELIEF], P[E_KREL])


@njit()
def _supply_s(p_sup: float, q_draw: float, q_pump: float, c_oil: float, gas: float, p_relief: float,
              k: float) -> tuple[float, float, float]:
    """Supply pressure rate ``dp_sup/dt`` [Pa/s] given the valves' total draw [m^3/s].

    Returns ``(rate, d rate/d p_sup at fixed draw, 1 / C)``: ``rate = (Q_pump - Q_draw -
    Q_relief) / C`` with ``Q_relief = k 0.5 (d + sqrt(d^2 + RELIEF_WIDTH^2))``,
    ``d = p_sup - p_relief``, and ``C = V_oil / beta_e + V_acc p_abs0 / p_abs^2`` (oil and
    isothermal gas, ``p_abs = p_sup + P_ATM``; ``gas = V_acc p_abs0`` [m^3 Pa]).
    """
    d = p_sup - p_relief
    root = math.sqrt(d * d + RELIEF_WIDTH * RELIEF_WIDTH)
    q_rel = k * 0.5 * (d + root)
    dq_rel = k * 0.5 * (1.0 + d / root)
    p_abs = p_sup + P_ATM
    if p_abs > P_ABS_FLOOR:
        c = c_oil + gas / (p_abs * p_abs)
        dc = -2.0 * gas / (p_abs * p_abs * p_abs)
    else:
        c = c_oil + gas / (P_ABS_FLOOR * P_ABS_FLOOR)
        dc = 0.0
    net = q_pump - q_draw - q_rel
    inv_c = 1.0 / c
    return net * inv_c, -dq_rel * inv_c - net * dc * inv_c * inv_c, inv_c


@njit(inline=True)
def _spool2_rows(x: NDArray[np.float64], u: float, P: NDArray[np.float64], a: int,
                 J: NDArray[np.float64]) -> None:
    """Jacobian rows of actuator ``a``'s second-order spool (:func:`_spool2`) into ``J``."""
    ix = 6 + 3 * a
    iv = 10 + a
    w = P[E_W]
    J[ix, ix] = 0.0
    J[ix, iv] = _spool2(x[ix], x[iv], u, P, a * N_PARAMS)[2]
    J[iv, ix] = -w * w
    J[iv, iv] = -2.0 * P[E_ZETA] * w


def state_size(P: NDArray[np.float64]) -> int:
    """States ``10 + n_extra`` of the packed arm plant(s) ``P`` (one row, or rows of one size)."""
    P2 = np.atleast_2d(P)
    sizes = 10 + 2 * (P2[:, E_SPOOL] > 0.0) + (P2[:, E_SUP] > 0.0)
    if np.any(sizes != sizes[0]):
        raise ValueError("the packed rows have different effects (state sizes); one size per batch")
    return int(sizes[0])


def effects_on(P: NDArray[np.float64]) -> bool:
    """Whether any packed row of ``P`` has an effect on (``P (N_PARAMS_ARM,)`` or ``(N, .)``)."""
    flags = P[..., [E_FRIC, E_SPOOL, E_SUP]]
    return bool(np.any(flags > 0.0))


def check_state(x: NDArray[np.float64], P: NDArray[np.float64]) -> int:
    """:func:`state_size` of ``P``, once the states ``x (..., n)`` have that size."""
    n = state_size(P)
    if x.shape[-1] != n:
        raise ValueError(f"state has {x.shape[-1]} entries; the packed plant has {n} (10 + effects' states)")
    return n


@njit()
def batch_out(x: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """The batch's new states, ``(N, 10 + n_extra)``, once every row's effects match that size."""
    for i in range(x.shape[0]):
        if 10 + (2 if P[i, E_SPOOL] > 0.0 else 0) + (1 if P[i, E_SUP] > 0.0 else 0) != x.shape[1]:
            raise ValueError("a packed row's effects do not match the state's size (10 + n_extra)")
    return np.empty((x.shape[0], x.shape[1]))
