"""Single-rod electrohydraulic actuator, eq. (2)-(6) of the paper, as pure functions over arrays.

State ``x = [y, ydot, p_a, p_b, x_v]`` with units ``[m, m/s, Pa, Pa, m]``; the batch axis is
first (``x`` has shape ``(..., 5)``). ``y = 0`` is mid-stroke, positive ``y`` extends the rod
(the cap-side chamber ``a`` grows). Pressures are gauge. Input ``u`` is the valve voltage [V];
``f_load`` is the external load force ``F_L`` [N] opposing extension, as in eq. (4).

Inside the normal range (chamber pressures in ``[p_r, p_s]``, spool inside its limit, away from
the end stops, ``|dp| >> dp_cr``) :func:`derivative` equals eq. (6). Outside it the documented
extensions hold (``docs/physics.md``):

* orifice flow (2) is defined for every pressure: the flow reverses when a chamber is above
  ``p_s`` or below ``p_r``, and near zero pressure drop it is regularized
  ``q = K dp / (dp^2 + dp_cr^2)^(1/4)`` (Modelica ``regRoot``), linear (laminar) for
  ``|dp| << dp_cr`` so that the flow's slope stays finite;
* below ``p_cav`` the effective bulk modulus falls linearly to (nearly) zero at ``p_vap``, so a
  chamber cannot be pulled below the cavitation floor (the pressure rate vanishes there);
* end stops at ``+-stroke/2`` are a stiff, damped, push-only contact;
* the spool saturates at ``+-x_vmax`` and the input at ``+-u_max``.

Note on eq. (6) as printed: its rod-side flow term ``-s_2 sqrt(p_s - x_4)`` has the wrong sign
for ``x_v < 0`` (it would lower ``p_b`` while the supply feeds chamber ``b``). This module follows
eq. (2)-(3) and the ``g_3`` of eq. (7), which agree with each other.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehagym.physics.params import EHAParams

__all__ = [
    "N_STATE",
    "bulk_modulus",
    "chamber_volumes",
    "cylinder_force",
    "derivative",
    "end_stop_force",
    "equilibrium_pressures",
    "equilibrium_state",
    "pressure_rates",
    "regularized_sqrt",
    "spool_rate",
    "valve_flows",
]

N_STATE = 5
#: Smallest fraction of ``beta_e`` kept at the cavitation floor (keeps ``dp/dt`` finite, > 0).
BETA_FLOOR = 1e-3

Array = NDArray[np.float64]


def regularized_sqrt(dp: ArrayLike, dp_cr: float) -> Array:
    """Signed square root with a laminar region: ``dp / (dp^2 + dp_cr^2)^(1/4)`` [sqrt(Pa)].

    Equals ``sign(dp) sqrt(|dp|)`` for ``|dp| >> dp_cr`` (relative error below 1 % for
    ``|dp| > 7 dp_cr``) and ``dp / sqrt(dp_cr)`` near zero, so its slope is at most
    ``1 / sqrt(dp_cr)``.
    """
    dp = np.asarray(dp, dtype=float)
    return dp / np.sqrt(np.sqrt(dp * dp + dp_cr * dp_cr))


def valve_flows(x_v: ArrayLike, p_a: ArrayLike, p_b: ArrayLike, p: EHAParams) -> tuple[Array, Array]:
    """Orifice flows of eq. (2), defined for all pressures.

    Parameters
    ----------
    x_v : array_like
        Spool position [m]; clipped to ``+-x_vmax``.
    p_a, p_b : array_like
        Chamber pressures, gauge [Pa].
    p : EHAParams
        Parameters.

    Returns
    -------
    Q_a : ndarray
        Flow into the cap-side chamber [m^3/s].
    Q_b : ndarray
        Flow out of the rod-side chamber [m^3/s] (the paper's sign convention in eq. (3)).
    """
    x_v = np.clip(x_v, -p.x_vmax, p.x_vmax)
    xp = np.maximum(x_v, 0.0)
    xn = np.minimum(x_v, 0.0)
    kq = p.K_q
    q_a = kq * (xp * regularized_sqrt(p.p_s - np.asarray(p_a), p.dp_cr)
                + xn * regularized_sqrt(np.asarray(p_a) - p.p_r, p.dp_cr))
    q_b = kq * (xp * regularized_sqrt(np.asarray(p_b) - p.p_r, p.dp_cr)
                + xn * regularized_sqrt(p.p_s - np.asarray(p_b), p.dp_cr))
    return q_a, q_b


def chamber_volumes(y: ArrayLike, p: EHAParams) -> tuple[Array, Array]:
    """Chamber volumes ``V_0a + A_a y`` and ``V_0b - A_b y`` [m^3] (``y`` in m)."""
    y = np.asarray(y, dtype=float)
    return p.V_0a + p.A_a * y, p.V_0b - p.A_b * y


def bulk_modulus(p_chamber: ArrayLike, p: EHAParams) -> Array:
    """Effective bulk modulus with the cavitation floor [Pa].

    ``beta_e`` at and above ``p_cav``; below it falls linearly to ``BETA_FLOOR * beta_e`` at
    ``p_vap`` and stays there, so a chamber pulled towards vacuum barely drops below ``p_vap``.
    """
    frac = (np.asarray(p_chamber, dtype=float) - p.p_vap) / (p.p_cav - p.p_vap)
    return p.beta_e * np.clip(frac, BETA_FLOOR, 1.0)


def pressure_rates(
    y: ArrayLike, ydot: ArrayLike, p_a: ArrayLike, p_b: ArrayLike, x_v: ArrayLike, p: EHAParams
) -> tuple[Array, Array]:
    """Chamber continuity, eq. (3): ``dp_a/dt`` and ``dp_b/dt`` [Pa/s]."""
    v_a, v_b = chamber_volumes(y, p)
    q_a, q_b = valve_flows(x_v, p_a, p_b, p)
    q_leak = p.C_tl * (np.asarray(p_a) - np.asarray(p_b))
    dp_a = bulk_modulus(p_a, p) / v_a * (q_a - p.A_a * np.asarray(ydot) - q_leak)
    dp_b = bulk_modulus(p_b, p) / v_b * (p.A_b * np.asarray(ydot) + q_leak - q_b)
    return dp_a, dp_b


def end_stop_force(y: ArrayLike, ydot: ArrayLike, p: EHAParams) -> Array:
    """Force of the end stops at ``+-stroke/2`` on the piston [N] (push-only spring-damper).

    Zero inside the stroke; beyond a stop by ``delta`` it is ``-k_stop delta - c_stop ydot``,
    never pulling the piston into the stop.
    """
    y = np.asarray(y, dtype=float)
    ydot = np.asarray(ydot, dtype=float)
    half = 0.5 * p.stroke
    over = np.maximum(y - half, 0.0)
    under = np.minimum(y + half, 0.0)
    f_hi = np.minimum(-p.k_stop * over - p.c_stop * ydot, 0.0) * (over > 0.0)
    f_lo = np.maximum(-p.k_stop * under - p.c_stop * ydot, 0.0) * (under < 0.0)
    return f_hi + f_lo


def cylinder_force(p_a: ArrayLike, p_b: ArrayLike, ydot: ArrayLike, p: EHAParams) -> Array:
    """Net hydraulic force minus viscous friction, ``p_a A_a - p_b A_b - b ydot`` [N]."""
    return p.A_a * np.asarray(p_a) - p.A_b * np.asarray(p_b) - p.b * np.asarray(ydot)


def spool_rate(x_v: ArrayLike, u: ArrayLike, p: EHAParams) -> Array:
    """Spool dynamics, eq. (5), ``dx_v/dt`` [m/s], with input and travel saturation."""
    x_v = np.asarray(x_v, dtype=float)
    u = np.clip(np.asarray(u, dtype=float), -p.u_max, p.u_max)
    rate = (p.K_sv * u - x_v) / p.T_sv
    at_hi = (x_v >= p.x_vmax) & (rate > 0.0)
    at_lo = (x_v <= -p.x_vmax) & (rate < 0.0)
    return np.where(at_hi | at_lo, 0.0, rate)


def derivative(x: ArrayLike, u: ArrayLike, f_load: ArrayLike, params: EHAParams) -> Array:
    """Right-hand side of the single-EHA model, eq. (6), in SI.

    Parameters
    ----------
    x : array_like, shape (..., 5)
        State ``[y, ydot, p_a, p_b, x_v]`` in ``[m, m/s, Pa, Pa, m]``.
    u : array_like, broadcastable to ``x[..., 0]``
        Valve voltage [V] (clipped to ``+-u_max``).
    f_load : array_like, broadcastable to ``x[..., 0]``
        External load force ``F_L`` [N] (positive opposes extension).
    params : EHAParams
        Plant parameters.

    Returns
    -------
    ndarray, shape (..., 5)
        ``dx/dt`` in ``[m/s, m/s^2, Pa/s, Pa/s, m/s]``.
    """
    x = np.asarray(x, dtype=float)
    p = params
    y, ydot, p_a, p_b, x_v = (x[..., i] for i in range(N_STATE))
    force = (cylinder_force(p_a, p_b, ydot, p) - p.K * y - np.asarray(f_load)
             + end_stop_force(y, ydot, p))
    dp_a, dp_b = pressure_rates(y, ydot, p_a, p_b, x_v, p)
    out = np.empty(np.broadcast_shapes(x.shape, np.shape(u) + (1,), np.shape(f_load) + (1,)))
    out[..., 0] = ydot
    out[..., 1] = force / p.m
    out[..., 2] = dp_a
    out[..., 3] = dp_b
    out[..., 4] = spool_rate(x_v, u, p)
    return out


def equilibrium_pressures(force: ArrayLike, p: EHAParams) -> tuple[Array, Array]:
    """Chamber pressures ``(p_a, p_b)`` [Pa] holding a static piston force ``force`` [N].

    Chooses the pair the valve settles to when holding still: the leakage flow from ``a`` to
    ``b`` balanced by the metering edges, found by solving ``p_a A_a - p_b A_b = force`` and the
    steady valve/leakage flow balance ``Q_a = Q_leak = Q_b`` at a small standing spool opening.
    """
    force = np.asarray(force, dtype=float)
    # Steady state with x_v > 0: Kq x_v sqrt(p_s - p_a) = C_tl (p_a - p_b) = Kq x_v sqrt(p_b - p_r)
    # => p_s - p_a = p_b - p_r  =>  p_b = p_s + p_r - p_a (same for x_v < 0 by symmetry).
    p_a = (force + p.A_b * (p.p_s + p.p_r)) / (p.A_a + p.A_b)
    p_b = p.p_s + p.p_r - p_a
    return p_a, p_b


def equilibrium_state(y: ArrayLike, force: ArrayLike, p: EHAParams) -> Array:
    """Static state ``[y, 0, p_a, p_b, x_v]`` holding the net piston force ``force`` [N] at ``y`` [m].

    ``force`` is what the hydraulics must supply, ``p_a A_a - p_b A_b`` (for the single EHA
    ``K y + F_L``). ``x_v`` is the standing spool opening whose metering flow equals the leakage
    ``C_tl (p_a - p_b)`` (about 28 um for the nominal plant at zero load: leakage is large).
    """
    y, force = np.broadcast_arrays(np.asarray(y, dtype=float), np.asarray(force, dtype=float))
    p_a, p_b = equilibrium_pressures(force, p)
    q_leak = p.C_tl * (p_a - p_b)
    drop = np.where(q_leak >= 0.0, p.p_s - p_a, p_a - p.p_r)
    x_v = q_leak / (p.K_q * regularized_sqrt(drop, p.dp_cr))
    return np.stack([y, np.zeros_like(y), p_a, p_b, x_v], axis=-1)
