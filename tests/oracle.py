"""The oracle: a readable, literal numpy transcription of the plant's equations.

The package computes the physics once, in the compiled kernels of ``ehagym.physics.eha_kernels``
and ``ehagym.physics.arm_kernels``. This module is the independent reference they are checked
against (``tests/test_kernels.py``, 1e-9 relative): eq. (2)-(6) of the paper with the documented
extensions (``docs/physics.md``), the two-link arm's Lagrange dynamics and triangle mounts, the
coupled plant, and a classical RK4 zero-order-hold loop. Pure numpy over arrays (batch axis first,
SI units); parameter objects are the package's ``EHAParams``, ``ArmParams`` and
``ArmPlantParams``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

BETA_FLOOR = 1e-3
N_STATE = 5
Array = NDArray[np.float64]


# ---- single EHA, eq. (2)-(6) -----------------------------------------------------------------
def regularized_sqrt(dp: ArrayLike, dp_cr: float) -> Array:
    """Signed square root with a laminar region: ``dp / (dp^2 + dp_cr^2)^(1/4)`` [sqrt(Pa)].

    Equals ``sign(dp) sqrt(|dp|)`` for ``|dp| >> dp_cr`` (relative error below 1 % for
    ``|dp| > 7 dp_cr``) and ``dp / sqrt(dp_cr)`` near zero, so its slope is at most
    ``1 / sqrt(dp_cr)``.
    """
    dp = np.asarray(dp, dtype=float)
    return dp / np.sqrt(np.sqrt(dp * dp + dp_cr * dp_cr))


def valve_flows(x_v: ArrayLike, p_a: ArrayLike, p_b: ArrayLike, p: Any) -> tuple[Array, Array]:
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


def chamber_volumes(y: ArrayLike, p: Any) -> tuple[Array, Array]:
    """Chamber volumes ``V_0a + A_a y`` and ``V_0b - A_b y`` [m^3] (``y`` in m)."""
    y = np.asarray(y, dtype=float)
    return p.V_0a + p.A_a * y, p.V_0b - p.A_b * y


def bulk_modulus(p_chamber: ArrayLike, p: Any) -> Array:
    """Effective bulk modulus with the cavitation floor [Pa].

    ``beta_e`` at and above ``p_cav``; below it falls linearly to ``BETA_FLOOR * beta_e`` at
    ``p_vap`` and stays there, so a chamber pulled towards vacuum barely drops below ``p_vap``.
    """
    frac = (np.asarray(p_chamber, dtype=float) - p.p_vap) / (p.p_cav - p.p_vap)
    return p.beta_e * np.clip(frac, BETA_FLOOR, 1.0)


def pressure_rates(
    y: ArrayLike, ydot: ArrayLike, p_a: ArrayLike, p_b: ArrayLike, x_v: ArrayLike, p: Any
) -> tuple[Array, Array]:
    """Chamber continuity, eq. (3): ``dp_a/dt`` and ``dp_b/dt`` [Pa/s]."""
    v_a, v_b = chamber_volumes(y, p)
    q_a, q_b = valve_flows(x_v, p_a, p_b, p)
    q_leak = p.C_tl * (np.asarray(p_a) - np.asarray(p_b))
    dp_a = bulk_modulus(p_a, p) / v_a * (q_a - p.A_a * np.asarray(ydot) - q_leak)
    dp_b = bulk_modulus(p_b, p) / v_b * (p.A_b * np.asarray(ydot) + q_leak - q_b)
    return dp_a, dp_b


def end_stop_force(y: ArrayLike, ydot: ArrayLike, p: Any) -> Array:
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


def cylinder_force(p_a: ArrayLike, p_b: ArrayLike, ydot: ArrayLike, p: Any) -> Array:
    """Net hydraulic force minus viscous friction, ``p_a A_a - p_b A_b - b ydot`` [N]."""
    return p.A_a * np.asarray(p_a) - p.A_b * np.asarray(p_b) - p.b * np.asarray(ydot)


def spool_rate(x_v: ArrayLike, u: ArrayLike, p: Any) -> Array:
    """Spool dynamics, eq. (5), ``dx_v/dt`` [m/s], with input and travel saturation."""
    x_v = np.asarray(x_v, dtype=float)
    u = np.clip(np.asarray(u, dtype=float), -p.u_max, p.u_max)
    rate = (p.K_sv * u - x_v) / p.T_sv
    at_hi = (x_v >= p.x_vmax) & (rate > 0.0)
    at_lo = (x_v <= -p.x_vmax) & (rate < 0.0)
    return np.where(at_hi | at_lo, 0.0, rate)


def derivative(x: ArrayLike, u: ArrayLike, f_load: ArrayLike, params: Any) -> Array:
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


# ---- steady state of a moving piston ----
def flow_balanced_pressures(
    force: Array, yd: Array, act: Any, n_iter: int = 40
) -> tuple[Array, Array, Array]:
    """Pressures and spool opening at which both chambers are steady while moving at ``yd``.

    Solves ``p_a A_a - p_b A_b = force`` with ``Q_a = A_a y' + Q_leak`` and
    ``Q_b = A_b y' + Q_leak`` from one spool opening (eq. (2)-(3) with ``dp/dt = 0``), by bisection
    on ``p_a`` starting from the static solution (``p_a + p_b = p_s + p_r``); where no
    such state exists inside ``[p_r, p_s]`` the static pressures are kept and ``x_v`` balances
    the cap side only.
    """
    p_a0 = (force + act.A_b * (act.p_s + act.p_r)) / (act.A_a + act.A_b)
    p_b0 = act.p_s + act.p_r - p_a0

    def parts(p_a: Array) -> tuple[Array, Array, Array]:
        p_b = (act.A_a * p_a - force) / act.A_b
        leak = act.C_tl * (p_a - p_b)
        dem_a = act.A_a * yd + leak
        dem_b = act.A_b * yd + leak
        return p_b, dem_a, dem_b

    def spool(p_a: Array, dem_a: Array) -> Array:
        drop = np.where(dem_a >= 0.0, act.p_s - p_a, p_a - act.p_r)
        return dem_a / (act.K_q * regularized_sqrt(drop, act.dp_cr))

    def resid(p_a: Array) -> Array:
        p_b, dem_a, dem_b = parts(p_a)
        q_b = valve_flows(spool(p_a, dem_a), p_a, p_b, act)[1]
        return q_b - dem_b

    lo = np.maximum((force + act.A_b * act.p_r) / act.A_a, act.p_r) + 1.0
    hi = np.minimum((force + act.A_b * act.p_s) / act.A_a, act.p_s) - 1.0
    ok = lo < hi
    lo = np.where(ok, lo, p_a0)
    hi = np.where(ok, hi, p_a0)
    r_lo, r_hi = resid(lo), resid(hi)
    ok &= np.sign(r_lo) * np.sign(r_hi) < 0.0
    for _ in range(n_iter):
        mid = 0.5 * (lo + hi)
        r_mid = resid(mid)
        left = np.sign(r_mid) == np.sign(r_lo)
        lo = np.where(left, mid, lo)
        r_lo = np.where(left, r_mid, r_lo)
        hi = np.where(left, hi, mid)
    p_a = np.where(ok, 0.5 * (lo + hi), p_a0)
    p_b, dem_a, _ = parts(p_a)
    p_b = np.where(ok, p_b, p_b0)
    return p_a, p_b, spool(p_a, dem_a)


# ---- two-link arm -------------------------------------------------------------------------
def mount_terms(q: ArrayLike, m: Any) -> tuple[Array, Array, Array]:
    """``L(q)`` [m], ``dL/dq`` [m/rad] and ``d^2L/dq^2`` [m/rad^2] of a mount in one pass."""
    phi = np.asarray(q, dtype=float) + m.offset
    ab = m.a * m.b
    s, c = np.sin(phi), np.cos(phi)
    ell = np.sqrt(m.a * m.a + m.b * m.b + 2.0 * ab * s)
    lev = ab * c / ell
    return ell, lev, -(ab * s + lev * lev) / ell


def _rod(m_rod: ArrayLike) -> tuple[float, float]:
    r = np.asarray(m_rod, dtype=float).reshape(2)
    return float(r[0]), float(r[1])


def mass_matrix(q: ArrayLike, p: Any, m_rod: ArrayLike = (0.0, 0.0)) -> Array:
    """Mass matrix ``M(q)`` [kg m^2], shape ``(..., 2, 2)``; ``m_rod`` [kg] the cylinders' moving masses."""
    q = np.asarray(q, dtype=float)
    mr1, mr2 = _rod(m_rod)
    q1, q2 = q[..., 0], q[..., 1]
    lev1 = mount_terms(q1, p.shoulder)[1]
    lev2 = mount_terms(q2, p.elbow)[1]
    k = p.l1 * p.s2 * np.cos(q2)
    out = np.empty(q.shape[:-1] + (2, 2))
    out[..., 0, 0] = p.J1 + p.J2 + (p.m2 + p.m_payload) * p.l1**2 + 2.0 * k + mr1 * lev1 * lev1
    out[..., 0, 1] = p.J2 + k
    out[..., 1, 0] = out[..., 0, 1]
    out[..., 1, 1] = p.J2 + mr2 * lev2 * lev2
    return out


def gravity_torque(q: ArrayLike, p: Any) -> Array:
    """Gravity term ``g(q)`` [N m], shape ``(..., 2)`` (the torque the joints must supply to hold)."""
    q = np.asarray(q, dtype=float)
    c12 = np.cos(q[..., 0] + q[..., 1])
    out = np.empty(q.shape)
    out[..., 0] = p.gravity * (p.s1 * np.cos(q[..., 0]) + p.s2 * c12)
    out[..., 1] = p.gravity * p.s2 * c12
    return out


def bias_forces(q: ArrayLike, qd: ArrayLike, p: Any, m_rod: ArrayLike = (0.0, 0.0)) -> Array:
    """``C(q, q') q' + g(q)`` [N m], shape ``(..., 2)``."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    mr1, mr2 = _rod(m_rod)
    q1, q2 = q[..., 0], q[..., 1]
    w1, w2 = qd[..., 0], qd[..., 1]
    h = p.l1 * p.s2 * np.sin(q2)
    c_rod1 = mr1 * mount_terms(q1, p.shoulder)[1] * mount_terms(q1, p.shoulder)[2]
    c_rod2 = mr2 * mount_terms(q2, p.elbow)[1] * mount_terms(q2, p.elbow)[2]
    out = gravity_torque(q, p)
    out[..., 0] += -h * (2.0 * w1 * w2 + w2 * w2) + c_rod1 * w1 * w1
    out[..., 1] += h * w1 * w1 + c_rod2 * w2 * w2
    return out


def forward_dynamics(
    q: ArrayLike, qd: ArrayLike, tau: ArrayLike, p: Any, m_rod: ArrayLike = (0.0, 0.0)
) -> Array:
    """Joint accelerations ``q'' = M^-1 (tau - C q' - g)`` [rad/s^2], shape ``(..., 2)``.

    Same terms as :func:`mass_matrix` and :func:`bias_forces`, computed in one pass (this is the
    inner loop of the coupled plant) and solved with the explicit 2x2 inverse.
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    tau = np.asarray(tau, dtype=float)
    mr1, mr2 = _rod(m_rod)
    q1, q2 = q[..., 0], q[..., 1]
    w1, w2 = qd[..., 0], qd[..., 1]
    _, lev1, curv1 = mount_terms(q1, p.shoulder)
    _, lev2, curv2 = mount_terms(q2, p.elbow)
    k = p.l1 * p.s2
    c2, s2 = np.cos(q2), np.sin(q2)
    c12 = np.cos(q1 + q2)
    j2 = p.J2
    m11 = p.J1 + j2 + (p.m2 + p.m_payload) * p.l1**2 + 2.0 * k * c2 + mr1 * lev1 * lev1
    m12 = j2 + k * c2
    m22 = j2 + mr2 * lev2 * lev2
    g2 = p.gravity * p.s2 * c12
    r1 = tau[..., 0] - (p.gravity * p.s1 * np.cos(q1) + g2 - k * s2 * (2.0 * w1 * w2 + w2 * w2)
                        + mr1 * lev1 * curv1 * w1 * w1)
    r2 = tau[..., 1] - (g2 + k * s2 * w1 * w1 + mr2 * lev2 * curv2 * w2 * w2)
    det = m11 * m22 - m12 * m12
    out = np.empty(np.broadcast_shapes(q.shape, tau.shape))
    out[..., 0] = (m22 * r1 - m12 * r2) / det
    out[..., 1] = (m11 * r2 - m12 * r1) / det
    return out


def inverse_dynamics(
    q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, p: Any, m_rod: ArrayLike = (0.0, 0.0)
) -> Array:
    """Joint torques ``tau = M q'' + C q' + g`` [N m], shape ``(..., 2)``."""
    m = mass_matrix(q, p, m_rod)
    qdd = np.asarray(qdd, dtype=float)
    return np.einsum("...ij,...j->...i", m, qdd) + bias_forces(q, qd, p, m_rod)


def tip_jacobian(q: ArrayLike, p: Any) -> Array:
    """Jacobian ``d(tip)/dq`` [m/rad], shape ``(..., 2, 2)``; ``tau = J^T f`` for a tip force ``f``."""
    q = np.asarray(q, dtype=float)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    s12, c12 = p.l2 * np.sin(q12), p.l2 * np.cos(q12)
    out = np.empty(q.shape[:-1] + (2, 2))
    out[..., 0, 0] = -p.l1 * np.sin(q1) - s12
    out[..., 0, 1] = -s12
    out[..., 1, 0] = p.l1 * np.cos(q1) + c12
    out[..., 1, 1] = c12
    return out


def tip_torque(q: ArrayLike, f_tip: ArrayLike, p: Any) -> Array:
    """Joint torques [N m] of a world-frame force ``f_tip`` [N] on the payload, ``J^T f``."""
    jac = tip_jacobian(q, p)
    f = np.asarray(f_tip, dtype=float)
    return np.stack(
        [jac[..., 0, 0] * f[..., 0] + jac[..., 1, 0] * f[..., 1],
         jac[..., 0, 1] * f[..., 0] + jac[..., 1, 1] * f[..., 1]],
        axis=-1,
    )


# ---- coupled plant ------------------------------------------------------------------------
def cylinder_kinematics(x: ArrayLike, params: Any) -> tuple[Array, Array]:
    """Cylinder positions from mid-stroke ``y`` [m] and velocities ``y'`` [m/s], each (..., 2)."""
    x = np.asarray(x, dtype=float)
    ys, yds = [], []
    for i, mount in enumerate(params.arm.mounts):
        ell, lev, _ = mount_terms(x[..., i], mount)
        ys.append(ell - mount.L_mid)
        yds.append(lev * x[..., 2 + i])
    return np.stack(ys, axis=-1), np.stack(yds, axis=-1)


def arm_plant_derivative(x: ArrayLike, u: ArrayLike, f_tip: ArrayLike, params: Any) -> Array:
    """Right-hand side of the coupled plant.

    Parameters
    ----------
    x : array_like, shape (..., 10)
        State ``[q1, q2, q1', q2', p_a1, p_b1, x_v1, p_a2, p_b2, x_v2]``
        in ``[rad, rad, rad/s, rad/s, Pa, Pa, m, Pa, Pa, m]``.
    u : array_like, shape (..., 2)
        Valve voltages [V] (clipped to ``+-u_max``).
    f_tip : array_like, shape (..., 2)
        World-frame force on the payload [N].
    params : ArmPlantParams
        Plant parameters.

    Returns
    -------
    ndarray, shape (..., 10)
        ``dx/dt``.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    f_tip = np.asarray(f_tip, dtype=float)
    out = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (10,), f_tip.shape[:-1] + (10,)))
    q, qd = x[..., 0:2], x[..., 2:4]
    tau = tip_torque(q, f_tip, params.arm)
    for i, (mount, act) in enumerate(zip(params.arm.mounts, params.actuators, strict=True)):
        ell, lev, _ = mount_terms(x[..., i], mount)
        y = ell - mount.L_mid
        yd = lev * x[..., 2 + i]
        p_a, p_b, x_v = x[..., 4 + 3 * i], x[..., 5 + 3 * i], x[..., 6 + 3 * i]
        force = cylinder_force(p_a, p_b, yd, act) + end_stop_force(y, yd, act)  # eq. (4)
        tau[..., i] += force * lev
        dp_a, dp_b = pressure_rates(y, yd, p_a, p_b, x_v, act)  # eq. (2)-(3)
        out[..., 4 + 3 * i] = dp_a
        out[..., 5 + 3 * i] = dp_b
        out[..., 6 + 3 * i] = spool_rate(x_v, u[..., i], act)  # eq. (5)
    out[..., 0:2] = qd
    out[..., 2:4] = forward_dynamics(q, qd, tau, params.arm, params.m_rod)
    return out


# ---- the coupled plant's bench effects (docs/physics.md, ehagym.physics.effects) ------------
def seal_friction(v: ArrayLike, e: Any) -> Array:
    """Seal friction opposing the piston velocity ``v`` [m/s], Coulomb + Stribeck, smoothed [N].

    ``F_f = (F_c + (F_s - F_c) exp(-(v/v_s)^2)) tanh(v/v_eps)``; ``F_s = 0`` reads as ``F_c``.
    """
    v = np.asarray(v, dtype=float)
    f_c = e.coulomb_force
    f_s = e.static_force if e.static_force > 0.0 else f_c
    return (f_c + (f_s - f_c) * np.exp(-(v / e.stribeck_velocity) ** 2)) * np.tanh(v / e.friction_smoothing)


def supply_valve_flows(x_v: ArrayLike, p_a: ArrayLike, p_b: ArrayLike, p_sup: ArrayLike, p: Any) -> tuple:
    """Eq. (2) fed at ``p_sup`` [Pa]: ``(Q_a, Q_b, Q_draw)``, the draw being the flow out of the supply."""
    x_v = np.clip(x_v, -p.x_vmax, p.x_vmax)
    xp = np.maximum(x_v, 0.0)
    xn = np.minimum(x_v, 0.0)
    from_supply_a = p.K_q * xp * regularized_sqrt(p_sup - np.asarray(p_a), p.dp_cr)
    from_supply_b = p.K_q * xn * regularized_sqrt(p_sup - np.asarray(p_b), p.dp_cr)
    q_a = from_supply_a + p.K_q * xn * regularized_sqrt(np.asarray(p_a) - p.p_r, p.dp_cr)
    q_b = p.K_q * xp * regularized_sqrt(np.asarray(p_b) - p.p_r, p.dp_cr) + from_supply_b
    return q_a, q_b, from_supply_a - from_supply_b


def second_order_spool(x_v: ArrayLike, v_v: ArrayLike, u: ArrayLike, p: Any, e: Any) -> tuple[Array, Array]:
    """``(dx_v/dt, dv_v/dt)`` of a second-order spool with eq. (5)'s input and travel saturation."""
    x_v = np.asarray(x_v, dtype=float)
    v_v = np.asarray(v_v, dtype=float)
    u = np.clip(np.asarray(u, dtype=float), -p.u_max, p.u_max)
    w, zeta = e.spool_frequency, e.spool_damping
    acc = w ** 2 * (p.K_sv * u - x_v) - 2.0 * zeta * w * v_v
    stopped = ((x_v >= p.x_vmax) & (v_v > 0.0)) | ((x_v <= -p.x_vmax) & (v_v < 0.0))
    return np.where(stopped, 0.0, v_v), acc


def supply_rate(p_sup: ArrayLike, q_draw: ArrayLike, params: Any, e: Any) -> Array:
    """``dp_sup/dt`` [Pa/s]: pump minus draw minus relief over the oil and isothermal gas capacitance."""
    p_sup = np.asarray(p_sup, dtype=float)
    act = params.upper
    over = p_sup - act.p_s
    q_relief = e.relief_gain * 0.5 * (over + np.sqrt(over ** 2 + 1e4 ** 2))
    p_abs = np.maximum(p_sup + 1.01325e5, 1e4)
    cap = e.supply_volume / act.beta_e + e.accumulator_volume * (act.p_s + 1.01325e5) / p_abs ** 2
    return (e.pump_flow - np.asarray(q_draw) - q_relief) / cap


def arm_plant_derivative_effects(x: ArrayLike, u: ArrayLike, f_tip: ArrayLike, params: Any, e: Any) -> Array:
    """Right-hand side of the coupled plant with the bench effects ``e`` (a ``PlantEffects``).

    State ``(..., 10 + n_extra)``: the ten of :func:`arm_plant_derivative`, then the spool
    velocities (upper, fore) [m/s] if ``e.spool_frequency > 0``, then ``p_sup`` [Pa] if
    ``e.pump_flow > 0``.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    friction = e.coulomb_force > 0.0 or e.static_force > 0.0
    spool2 = e.spool_frequency > 0.0
    supply = e.pump_flow > 0.0
    n = 10 + 2 * spool2 + supply
    out = np.zeros(np.broadcast_shapes(x.shape, u.shape[:-1] + (n,)))
    q, qd = x[..., 0:2], x[..., 2:4]
    tau = tip_torque(q, f_tip, params.arm)
    q_draw = 0.0
    for i, (mount, act) in enumerate(zip(params.arm.mounts, params.actuators, strict=True)):
        ell, lev, _ = mount_terms(x[..., i], mount)
        y = ell - mount.L_mid
        yd = lev * x[..., 2 + i]
        p_a, p_b, x_v = x[..., 4 + 3 * i], x[..., 5 + 3 * i], x[..., 6 + 3 * i]
        force = cylinder_force(p_a, p_b, yd, act) + end_stop_force(y, yd, act)
        if friction:
            force = force - seal_friction(yd, e)
        tau[..., i] += force * lev
        p_feed = x[..., n - 1] if supply else act.p_s
        q_a, q_b, draw = supply_valve_flows(x_v, p_a, p_b, p_feed, act)
        q_draw = q_draw + draw
        v_a, v_b = chamber_volumes(y, act)
        q_leak = act.C_tl * (p_a - p_b)
        out[..., 4 + 3 * i] = bulk_modulus(p_a, act) / v_a * (q_a - act.A_a * yd - q_leak)
        out[..., 5 + 3 * i] = bulk_modulus(p_b, act) / v_b * (act.A_b * yd + q_leak - q_b)
        if spool2:
            out[..., 6 + 3 * i], out[..., 10 + i] = second_order_spool(x_v, x[..., 10 + i], u[..., i], act, e)
        else:
            out[..., 6 + 3 * i] = spool_rate(x_v, u[..., i], act)
    if supply:
        out[..., n - 1] = supply_rate(x[..., n - 1], q_draw, params, e)
    out[..., 0:2] = qd
    out[..., 2:4] = forward_dynamics(q, qd, tau, params.arm, params.m_rod)
    return out


# ---- RK4 with the inputs held --------------------------------------------------------------
def rk4_step(f: Callable[..., Array], x: Array, h: float, *args: Any) -> Array:
    """One classical RK4 step of size ``h`` [s] for ``dx/dt = f(x, *args)``."""
    k1 = f(x, *args)
    k2 = f(x + 0.5 * h * k1, *args)
    k3 = f(x + 0.5 * h * k2, *args)
    k4 = f(x + h * k3, *args)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_hold(f: Callable[..., Array], x: Array, dt: float, n_sub: int, *args: Any) -> Array:
    """Advance ``x`` by one control period ``dt`` [s] with ``n_sub`` RK4 sub-steps, inputs held."""
    h = dt / n_sub
    x = np.asarray(x, dtype=float)
    for _ in range(n_sub):
        x = rk4_step(f, x, h, *args)
    return x
