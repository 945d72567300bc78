"""The coupled arm's equations and its period kernel without effects, compiled, on plain arrays.

The rigid body ``M(q) q'' + C(q, q') q' + g(q) = tau`` and the mounts of :mod:`ehagym.physics.arm`,
each cylinder's hydraulics from :mod:`ehagym.physics.eha_kernels` (eq. (2)-(5) with the cylinder
position and rate read through its mount), and the coupled plant's stepping over one control
period: RK4 sub-steps (``tol == 0``) or error-controlled RODAS4 (``tol > 0``,
:mod:`ehagym.physics.integrate`), with an analytic Jacobian in the rates, pressures and spools and
forward differences in the two joint angles.

The kernels know arrays only. The packed vector (:data:`N_PARAMS_ARM` entries) holds the upper
actuator's :data:`~ehagym.physics.eha_kernels.N_PARAMS` entries, the forearm actuator's, the
arm's constants at the indices ``J_*`` below, then the bench effects' block (zeros: none; with
effects the states grow to ``10 + n_extra``, :mod:`ehagym.physics.effect_kernels`); it is filled
by :func:`ehagym.physics.coupled.pack_arm` (the arm's part alone by ``arm.pack_arm_body``).
State ``x = [q1, q2, q1', q2', p_a1, p_b1, x_v1, p_a2, p_b2, x_v2]``. The public kernels, which
dispatch to the effects' kernel (:mod:`ehagym.physics.arm_fx_kernels`) when ``P`` turns effects on,
are :mod:`ehagym.physics.arm_kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ehagym.physics import effect_kernels as _fx
from ehagym.physics.effect_kernels import _draw, _fric, _spool2, _spool2_rows, _supply
from ehagym.physics.eha_kernels import I_AA, I_AB, I_PS, N_PARAMS, _hyd_jac_ps, _hyd_ps_q
from ehagym.physics.integrate import (
    _H_MIN_FRAC,
    _R_STAGES,
    _ros_control,
    _ros_finish,
    _ros_probe_out,
    _ros_stage_point,
    _ros_stage_solve,
    _ros_stage_solve_split,
    _ros_start,
    _ros_start_split,
    _ros_work,
    _u_pattern_size,
)
from ehagym.physics.jit import njit, prange

__all__ = ["ARM_HYD_ERR_SCALE", "N_PARAMS_ARM"]

# ---- coupled arm (two links + two EHAs) ----------------------------------------------------------
# Packed layout: upper actuator [0, N_PARAMS), forearm actuator [N_PARAMS, 2 N_PARAMS), then the arm.
_AO = 2 * N_PARAMS
J_L1, J_L2, J_L1S2, J_S1, J_S2, J_M00C, J_J2, J_G, J_MR1, J_MR2 = range(_AO, _AO + 10)
J_SA, J_SB, J_SOFF, J_SLMID, J_EA, J_EB, J_EOFF, J_ELMID = range(_AO + 10, _AO + 18)
J_ERR = _AO + 18  # four error scales of q1, q2, q1', q2' [rad, rad, rad/s, rad/s]
#: Length of the coupled plant's packed parameter vector: the actuators, the arm's 22 constants,
#: then the effects block of :mod:`ehagym.physics.effect_kernels` (zeros: no effects).
N_PARAMS_ARM = _AO + 22 + _fx.N_EFFECTS
assert _fx.E0 == _AO + 22
#: Error scales of the arm's hydraulic states [Pa, Pa, m] (the joint scales are in the packed vector:
#: 1 um and 1e-4 m/s of cylinder travel mapped through each mount's mid-stroke moment arm).
ARM_HYD_ERR_SCALE = np.array([1e4, 1e4, 1e-6])


@njit()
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


@njit(inline=True)
def _tip_torque(q1: float, q2: float, fx: float, fy: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """Joint torques [N m] of a world-frame force ``(fx, fy)`` [N] on the payload, ``J^T f``."""
    q12 = q1 + q2
    return _tip_torque_t(math.sin(q1), math.cos(q1), math.sin(q12), math.cos(q12), fx, fy, P)


@njit(inline=True)
def _tip_torque_t(s1: float, c1: float, s12: float, c12: float, fx: float, fy: float,
                  P: NDArray[np.float64]) -> tuple[float, float]:
    """:func:`_tip_torque` from ``sin``, ``cos`` of ``q1`` and of ``q1 + q2``."""
    l1 = P[J_L1]
    l2 = P[J_L2]
    ls12 = l2 * s12
    lc12 = l2 * c12
    return (-l1 * s1 - ls12) * fx + (l1 * c1 + lc12) * fy, -ls12 * fx + lc12 * fy


@njit()
def _tip_jac(q1: float, q2: float, P: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """Tip Jacobian ``d(tip)/dq`` [m/rad] as ``(J00, J01, J10, J11)``."""
    l1 = P[J_L1]
    l2 = P[J_L2]
    q12 = q1 + q2
    s12 = l2 * math.sin(q12)
    c12 = l2 * math.cos(q12)
    return -l1 * math.sin(q1) - s12, -s12, l1 * math.cos(q1) + c12, c12


@njit(inline=True)
def _arm_mass(q2: float, lev1: float, lev2: float, P: NDArray[np.float64]) -> tuple[float, float, float]:
    """Mass matrix entries ``(M11, M12, M22)`` [kg m^2] (``lev_i`` the mounts' moment arms)."""
    k = P[J_L1S2] * math.cos(q2)
    m00 = P[J_M00C] + 2.0 * k + P[J_MR1] * lev1 * lev1
    m01 = P[J_J2] + k
    m11 = P[J_J2] + P[J_MR2] * lev2 * lev2
    return m00, m01, m11


@njit(inline=True)
def _arm_gravity(q1: float, q2: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """Gravity torques ``g(q)`` [N m]."""
    return _arm_gravity_t(math.cos(q1), math.cos(q1 + q2), P)


@njit(inline=True)
def _arm_gravity_t(c1: float, c12: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """:func:`_arm_gravity` from ``cos(q1)`` and ``cos(q1 + q2)``."""
    g = P[J_G]
    return g * (P[J_S1] * c1 + P[J_S2] * c12), g * P[J_S2] * c12


@njit(inline=True)
def _arm_bias(q1: float, q2: float, w1: float, w2: float, lev1: float, curv1: float, lev2: float,
              curv2: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """``C(q, q') q' + g(q)`` [N m] (``lev_i``, ``curv_i``: the mounts' ``L'`` and ``L''``)."""
    g0, g1 = _arm_gravity(q1, q2, P)
    return _arm_bias_hg(P[J_L1S2] * math.sin(q2), g0, g1, w1, w2, lev1, curv1, lev2, curv2, P)


@njit(inline=True)
def _arm_bias_hg(h: float, g0: float, g1: float, w1: float, w2: float, lev1: float, curv1: float,
                 lev2: float, curv2: float, P: NDArray[np.float64]) -> tuple[float, float]:
    """:func:`_arm_bias` from the Coriolis coefficient ``h = l1 s2 sin(q2)`` [kg m^2] and ``g(q)``."""
    b0 = g0 + (-h * (2.0 * w1 * w2 + w2 * w2) + P[J_MR1] * lev1 * curv1 * w1 * w1)
    b1 = g1 + (h * w1 * w1 + P[J_MR2] * lev2 * curv2 * w2 * w2)
    return b0, b1


@njit()
def _solve2(m00: float, m01: float, m11: float, r0: float, r1: float) -> tuple[float, float]:
    """``M^-1 r`` for the symmetric 2x2 mass matrix (explicit inverse)."""
    det = m00 * m11 - m01 * m01
    return (m11 * r0 - m01 * r1) / det, (m00 * r1 - m01 * r0) / det


@njit(inline=True)
def _arm_act(q: float, w: float, p_a: float, p_b: float, x_v: float, u: float, P: NDArray[np.float64],
             a: int, p_s: float, eff: bool) -> tuple[float, float, float, float, float, float, float, float]:
    """Actuator ``a`` (0 shoulder, 1 elbow) of the arm at its joint angle ``q`` and rate ``w``.

    Returns ``(L, L', L'', tau, dp_a/dt, dp_b/dt, dx_v/dt, Q_draw)``: the mount (:func:`_mount`),
    the joint torque ``tau = (f_cyl + f_stop) L'`` of the cylinder force (eq. (4) without ``K y``
    and ``F_L``; with seal friction, minus ``F_f(y')``) and the rates of eq. (2), (3), (5) at
    ``y = L - L_mid``, ``y' = L' w``, the valve fed at ``p_s`` [Pa]; ``eff``: read the effects.
    ``Q_draw`` [m^3/s] is the valve's flow out of the supply with ``eff`` (the flow into the cap
    side while the spool is open that way, the flow out of the rod side's port the other way:
    the numbers ``effect_kernels._draw`` gives), zero without. With second-order spools
    ``dx_v/dt`` is 0 here (the caller writes the spool's own, ``effect_kernels._spool2``).
    """
    m = J_SA + 4 * a
    ell, lev, curv = _mount(q, P[m], P[m + 1], P[m + 2])
    y = ell - P[m + 3]
    yd = lev * w
    f_cyl, f_stop, dpa, dpb, dxv, q_a, q_b = _hyd_ps_q(y, yd, p_a, p_b, x_v, u, P, a * N_PARAMS, p_s,
                                                       not (eff and P[_fx.E_SPOOL] > 0.0))
    q_draw = 0.0
    if eff:
        q_draw = q_a if x_v > 0.0 else (-q_b if x_v < 0.0 else 0.0)
        if P[_fx.E_FRIC] > 0.0:
            f_cyl -= _fric(yd, P)[0]
    return ell, lev, curv, (f_cyl + f_stop) * lev, dpa, dpb, dxv, q_draw


@njit(inline=True)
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


@njit(inline=True)
def _arm_fk(x: NDArray[np.float64], lo: int, hi: int, u0: float, u1: float, fx: float, fy: float,
            P: NDArray[np.float64], out: NDArray[np.float64], keep: NDArray[np.float64], eff: bool) -> None:
    """Coupled-plant right-hand side ``dx/dt`` into ``out (10,)``, its intermediates into ``keep``.

    Each cylinder's force (eq. (4) without ``K y`` and ``F_L``) drives its joint through the mount,
    ``tau_i = F_i L_i'``; its chambers and spool follow eq. (2), (3), (5); the rigid body gives
    ``q'' = M^-1 (tau + J^T f_tip - C q' - g)`` (:func:`_arm_act`, :func:`_arm_body`).
    ``keep (N_KEEP,)``: ``L, L', L'', tau`` of the shoulder, then of the elbow, then
    ``M11, M12, M22, h`` (the Jacobian reads them).

    Only the actuators ``lo <= a < hi`` are evaluated (``0, 2``: the whole plant); the others'
    entries of ``out`` and ``keep`` are read as they are. A joint-angle difference of the Jacobian
    moves one actuator, so it re-evaluates that one and the rigid body: the numbers a whole
    evaluation gives (the supply row does not depend on the joint angles: only a whole evaluation
    writes it).

    With effects (:mod:`ehagym.physics.effect_kernels`), ``x`` and ``out`` have ``10 + n_extra``
    entries: spool velocities' rates at 10, 11 (second order), the supply pressure's rate last.
    """
    spool = eff and P[_fx.E_SPOOL] > 0.0
    sup = eff and P[_fx.E_SUP] > 0.0
    isup = 12 if spool else 10
    ps0 = x[isup] if sup else P[I_PS]
    ps1 = x[isup] if sup else P[N_PARAMS + I_PS]
    q = 0.0
    for a in range(lo, hi):
        (keep[4 * a], keep[4 * a + 1], keep[4 * a + 2], keep[4 * a + 3], out[4 + 3 * a], out[5 + 3 * a],
         out[6 + 3 * a], q_a) = _arm_act(x[a], x[2 + a], x[4 + 3 * a], x[5 + 3 * a], x[6 + 3 * a],
                                         u0 if a == 0 else u1, P, a, ps0 if a == 0 else ps1, eff)
        q += q_a
        if spool:
            out[6 + 3 * a], out[10 + a], _ = _spool2(x[6 + 3 * a], x[10 + a], u0 if a == 0 else u1, P,
                                                     a * N_PARAMS)
    if sup and lo == 0 and hi == 2:  # both valves' draw (the flows the valves computed)
        out[isup] = _supply(x[isup], q, P)[0]
    out[2], out[3], keep[8], keep[9], keep[10], keep[11] = _arm_body(
        x[0], x[1], x[2], x[3], fx, fy, keep[1], keep[2], keep[3], keep[5], keep[6], keep[7], P)
    out[0] = x[2]
    out[1] = x[3]


@njit(inline=True)
def _arm_jac(x: NDArray[np.float64], u0: float, u1: float, P: NDArray[np.float64], keep: NDArray[np.float64],
             J: NDArray[np.float64], eff: bool) -> None:
    """Jacobian of the coupled plant into ``J (n, n)`` but its two joint-angle columns.

    ``keep``: :func:`_arm_fk` at ``x``. Analytic in the joint rates, pressures and spools (every
    stiff coupling) and in the effects' states; the joint-angle columns (mount geometry, mass
    matrix, gravity: slow terms) are forward differences (:func:`_arm_fd_point`,
    :func:`_arm_fd_column`).
    """
    fric = eff and P[_fx.E_FRIC] > 0.0
    spool = eff and P[_fx.E_SPOOL] > 0.0
    sup = eff and P[_fx.E_SUP] > 0.0
    isup = 12 if spool else 10
    ddraw_dps = 0.0
    q_draw = 0.0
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
        p_s = x[isup] if sup else P[o + I_PS]
        (df_dy, df_dyd, a_y, a_yd, a_pa, a_pb, a_xv,
         b_y, b_yd, b_pa, b_pb, b_xv, dxv) = _hyd_jac_ps(y, yd, x[4 + 3 * a], x[5 + 3 * a], x[6 + 3 * a],
                                                        u0 if a == 0 else u1, P, o, p_s)
        if fric:
            df_dyd -= _fric(yd, P)[1]
        ia = 4 + 3 * a
        # pressure rows: d/d(w_a) through yd = lev w_a; own pressures and spool
        J[ia, 2 + a] = a_yd * lev
        J[ia + 1, 2 + a] = b_yd * lev
        J[ia, ia], J[ia, ia + 1], J[ia, ia + 2] = a_pa, a_pb, a_xv
        J[ia + 1, ia], J[ia + 1, ia + 1], J[ia + 1, ia + 2] = b_pa, b_pb, b_xv
        J[ia + 2, ia + 2] = dxv
        if spool:
            _spool2_rows(x, u0 if a == 0 else u1, P, a, J)
        if sup:
            dq, q_pa, q_pb, q_xv, q_ps, pa_ps, pb_ps = _draw(y, x[ia + 2], x[ia], x[ia + 1], p_s, P, o)
            q_draw += dq
            ddraw_dps += q_ps
            J[ia, isup] = pa_ps
            J[ia + 1, isup] = pb_ps
            J[isup, ia], J[isup, ia + 1], J[isup, ia + 2] = -q_pa, -q_pb, -q_xv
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
    if sup:
        _, d_ps, inv_c = _supply(x[isup], q_draw, P)
        for c in range(4, 10):
            J[isup, c] *= inv_c
        J[isup, isup] = d_ps - ddraw_dps * inv_c


@njit(inline=True)
def _arm_fd_point(y: NDArray[np.float64], c: int, keep0: NDArray[np.float64], z: NDArray[np.float64],
                  fz: NDArray[np.float64], f0: NDArray[np.float64], keep: NDArray[np.float64],
                  n: int) -> float:
    """Set up the forward difference in joint angle ``c`` at ``y``; return its step [rad].

    ``z = y`` with ``z[c]`` moved by the step; ``fz``, ``keep`` start from ``f0`` and ``keep0``
    (:func:`_arm_fk` at ``y``), so re-evaluating actuator ``c`` and the rigid body into them
    (``_arm_fk(z, c, c + 1, ...)``) completes ``f(z)``.
    """
    for i in range(n):
        z[i] = y[i]
        fz[i] = f0[i]
    for i in range(N_KEEP):
        keep[i] = keep0[i]
    d = 1.5e-8 * max(abs(y[c]), 1.0)
    z[c] = y[c] + d
    return d


@njit(inline=True)
def _arm_fd_column(J: NDArray[np.float64], c: int, fz: NDArray[np.float64], f0: NDArray[np.float64],
                   d: float, n: int) -> None:
    """Column ``c`` of the Jacobian, ``(f(z) - f(y)) / d`` (:func:`_arm_fd_point`), ``n`` rows."""
    for i in range(n):
        J[i, c] = (fz[i] - f0[i]) / d


@njit()
def _arm_one(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
             P: NDArray[np.float64], dt: float, n_sub: int, tol: float, out: NDArray[np.float64]) -> int:
    """One control period of the coupled plant, inputs held; returns the steps attempted.

    ``tol > 0``: error-controlled RODAS4 (as ``eha_kernels._eha_ros``); otherwise ``n_sub`` RK4 sub-steps
    of ``dt / n_sub``. The state has ``n = 10 + n_extra`` entries (the effects' states after the
    ten, as the flags in ``P`` say); the new state goes into ``out (n,)``. With ``dt == 0`` no step
    is taken: ``out (n + n^2,)`` receives ``f(x)`` and then the Jacobian at ``x`` (row-major), the
    evaluations the first RODAS4 stage makes (:func:`arm_rhs`, :func:`arm_jac`).

    Both schemes and the probe share one call site of the right-hand side and one of the Jacobian
    (each inlined). This kernel is the plant without effects (the effects block of ``P`` is not
    read, 10 states); :func:`ehagym.physics.arm_fx_kernels._arm_one_fx` is the same period loop
    (:func:`_arm_period`) compiled with the effects, a kernel of its own so that a plant without
    them compiles and runs the code it would without the effects block.
    """
    return _arm_period(x, u, f_tip, P, dt, n_sub, tol, out, 10, False, False)


@njit(inline=True)
def _arm_period(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                P: NDArray[np.float64], dt: float, n_sub: int, tol: float, out: NDArray[np.float64], n: int,
                eff: bool, split: bool) -> int:
    """The period loop of :func:`_arm_one` for ``n`` states, the effects read when ``eff``.

    ``split`` (the 13 states of second-order spools and the finite supply): the RODAS4 stages
    solve each spool's pair of states on its own, then the nine others
    (``integrate._ros_start_split``, ``integrate._ros_stage_solve_split``; the pairs
    ``effect_kernels.SPOOL_PAIRS``, whose rates read the pair and the command only).
    """
    u0, u1, fx, fy = u[0], u[1], f_tip[0], f_tip[1]
    probe = dt == 0.0
    rk4 = not tol > 0.0 and not probe
    y = out
    for i in range(n):
        y[i] = x[i]
    fw, ch, piv = _ros_work(n, _u_pattern_size(n) if split else 0)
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
    for i in range(10, n):
        scale[i] = _fx.EFFECT_ERR_SCALE[0] if i < 12 and P[_fx.E_SPOOL] > 0.0 else _fx.EFFECT_ERR_SCALE[1]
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
                    _arm_fk(ys, lo, hi, u0, u1, fx, fy, P, fs, keep, eff)
                    if rk4 or s > 0:
                        break
                    if ev == 0:
                        for i in range(n):
                            f0[i] = fs[i]
                        for i in range(N_KEEP):
                            keep0[i] = keep[i]
                        _arm_jac(y, u0, u1, P, keep, J, eff)
                    else:
                        _arm_fd_column(J, ev - 1, fs, f0, d, n)
                    if ev == 2:
                        break
                    d = _arm_fd_point(y, ev, keep0, ys, fs, f0, keep, n)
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
                if split:
                    h = _ros_start_split(G, J, ch, piv, fs, f0, t, h, dt, h_min, _fx.SPOOL_PAIRS,
                                         _fx.COUPLED_FULL)
                else:
                    h = _ros_start(G, J, ch, piv, fs, f0, t, h, dt, h_min)
            if split:  # fw[r + 4], a vector the plant may use: the coupled states' right-hand side
                _ros_stage_solve_split(fs, K, s, ch, G, J, piv, _fx.SPOOL_PAIRS, _fx.COUPLED_FULL, fw, r + 4)
            else:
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


@njit()
def _arm_step(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
              P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = np.empty(10)
    _arm_one(x, u, f_tip, P, dt, n_sub, tol, out)
    return out


@njit()
def _arm_batch_serial(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                      P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = np.empty((x.shape[0], 10))
    for i in range(x.shape[0]):
        _arm_one(x[i], u[i], f_tip[i], P[i], dt, n_sub, tol, out[i])
    return out


@njit(parallel=True)
def _arm_batch_parallel(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                        P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = np.empty((x.shape[0], 10))
    for i in prange(x.shape[0]):
        _arm_one(x[i], u[i], f_tip[i], P[i], dt, n_sub, tol, out[i])
    return out
