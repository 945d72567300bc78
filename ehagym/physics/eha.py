"""Single-rod electrohydraulic actuator, eq. (2)-(6) of the paper, as functions over arrays.

Every function here broadcasts its inputs and calls the compiled scalar kernels of
:mod:`ehagym.physics.eha_kernels` (the one implementation of the equations), through the
elementwise loops of :mod:`ehagym.physics.array_kernels`; only the static solutions
:func:`equilibrium_pressures` and :func:`equilibrium_state` are closed-form numpy.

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

import functools

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehagym.physics import array_kernels
from ehagym.physics.eha_kernels import BETA_FLOOR
from ehagym.physics.params import EHAParams, pack

__all__ = [
    "BETA_FLOOR",
    "N_STATE",
    "bulk_modulus",
    "chamber_volumes",
    "cylinder_force",
    "derivative",
    "end_stop_force",
    "equilibrium_pressures",
    "equilibrium_state",
    "packed",
    "pressure_rates",
    "regularized_sqrt",
    "spool_rate",
    "valve_flows",
]

N_STATE = 5

Array = NDArray[np.float64]


@functools.lru_cache(maxsize=256)
def packed(p: EHAParams) -> Array:
    """The kernels' parameter vector of ``p`` (:func:`~ehagym.physics.params.pack`), cached per plant."""
    return pack(p)


def _flat(*arrays: ArrayLike) -> tuple[tuple[int, ...], list[Array]]:
    """Broadcast the arguments; return the common shape and each as a flat contiguous float64 array."""
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    shape = arrs[0].shape
    return shape, [np.ascontiguousarray(a).reshape(-1) for a in arrs]


def regularized_sqrt(dp: ArrayLike, dp_cr: float) -> Array:
    """Signed square root with a laminar region: ``dp / (dp^2 + dp_cr^2)^(1/4)`` [sqrt(Pa)].

    Equals ``sign(dp) sqrt(|dp|)`` for ``|dp| >> dp_cr`` (relative error below 1 % for
    ``|dp| > 7 dp_cr``) and ``dp / sqrt(dp_cr)`` near zero, so its slope is at most
    ``1 / sqrt(dp_cr)``.
    """
    shape, (d,) = _flat(dp)
    return array_kernels.v_rsqrt(d, float(dp_cr)).reshape(shape)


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
    shape, (xv, pa, pb) = _flat(x_v, p_a, p_b)
    qa, qb = array_kernels.v_valve(xv, pa, pb, packed(p))
    return qa.reshape(shape), qb.reshape(shape)


def chamber_volumes(y: ArrayLike, p: EHAParams) -> tuple[Array, Array]:
    """Chamber volumes ``V_0a + A_a y`` and ``V_0b - A_b y`` [m^3] (``y`` in m)."""
    shape, (yf,) = _flat(y)
    va, vb = array_kernels.v_volumes(yf, packed(p))
    return va.reshape(shape), vb.reshape(shape)


def bulk_modulus(p_chamber: ArrayLike, p: EHAParams) -> Array:
    """Effective bulk modulus with the cavitation floor [Pa].

    ``beta_e`` at and above ``p_cav``; below it falls linearly to ``BETA_FLOOR * beta_e`` at
    ``p_vap`` and stays there, so a chamber pulled towards vacuum barely drops below ``p_vap``.
    """
    shape, (pc,) = _flat(p_chamber)
    return array_kernels.v_beta(pc, packed(p)).reshape(shape)


def pressure_rates(
    y: ArrayLike, ydot: ArrayLike, p_a: ArrayLike, p_b: ArrayLike, x_v: ArrayLike, p: EHAParams
) -> tuple[Array, Array]:
    """Chamber continuity, eq. (3): ``dp_a/dt`` and ``dp_b/dt`` [Pa/s]."""
    shape, (y, yd, pa, pb, xv) = _flat(y, ydot, p_a, p_b, x_v)
    da, db = array_kernels.v_pressure_rates(y, yd, pa, pb, xv, packed(p))
    return da.reshape(shape), db.reshape(shape)


def end_stop_force(y: ArrayLike, ydot: ArrayLike, p: EHAParams) -> Array:
    """Force of the end stops at ``+-stroke/2`` on the piston [N] (push-only spring-damper).

    Zero inside the stroke; beyond a stop by ``delta`` it is ``-k_stop delta - c_stop ydot``,
    never pulling the piston into the stop.
    """
    shape, (y, yd) = _flat(y, ydot)
    return array_kernels.v_stop(y, yd, packed(p)).reshape(shape)


def cylinder_force(p_a: ArrayLike, p_b: ArrayLike, ydot: ArrayLike, p: EHAParams) -> Array:
    """Net hydraulic force minus viscous friction, ``p_a A_a - p_b A_b - b ydot`` [N]."""
    shape, (pa, pb, yd) = _flat(p_a, p_b, ydot)
    return array_kernels.v_cyl(pa, pb, yd, packed(p)).reshape(shape)


def spool_rate(x_v: ArrayLike, u: ArrayLike, p: EHAParams) -> Array:
    """Spool dynamics, eq. (5), ``dx_v/dt`` [m/s], with input and travel saturation."""
    shape, (xv, u) = _flat(x_v, u)
    return array_kernels.v_spool(xv, u, packed(p)).reshape(shape)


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
    if x.shape[-1:] != (N_STATE,):
        raise ValueError(f"x must have shape (..., {N_STATE}), got {x.shape}")
    u = np.asarray(u, dtype=float)
    f_load = np.asarray(f_load, dtype=float)
    shape = np.broadcast_shapes(x.shape[:-1], u.shape, f_load.shape)
    xs = np.ascontiguousarray(np.broadcast_to(x, shape + (N_STATE,))).reshape(-1, N_STATE)
    us = np.ascontiguousarray(np.broadcast_to(u, shape)).reshape(-1)
    fs = np.ascontiguousarray(np.broadcast_to(f_load, shape)).reshape(-1)
    return array_kernels.v_eha_rhs(xs, us, fs, packed(params)).reshape(shape + (N_STATE,))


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
