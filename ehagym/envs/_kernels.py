"""The environments' step, once: one compiled kernel per control period for a batch of envs.

:func:`env_step` advances the physics of every env (the plant kernels of
:mod:`ehagym.physics.eha_kernels` and :mod:`ehagym.physics.arm_kernels`) and writes, per env, the
plant outputs, the sensor model (:func:`ehagym.scenario.sensors.encoder_position`, the velocity
filter, pressure noise and quantization), the observation, the constraint values, the termination
flags and the reward terms into preallocated arrays. The single env is a batch of one; the vector
env is a batch of N; with ``mode=OBSERVE`` the same kernel only observes (after a reset: no
physics, no filter update, no reward). Envs are independent, so the parallel variant (numba
``prange`` over envs) gives bit for bit the serial result.

Layouts (``na`` actuators, ``N_FIELDS`` observation fields per actuator, :mod:`ehagym.envs.layout`):

``vals (N_VALS, n, na)`` float64, planes :data:`VALS` (true outputs, measured signals, constraint
values, the applied voltage); ``flags (N_FLAGS, n)`` bool, rows :data:`FLAGS`;
``rew (N_REW, n)`` float64, rows :data:`REW` (the reward terms and their sum). Each plane / row
is C-contiguous, so the info entries are views of them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ehagym.physics.arm_kernels import _arm_one, _mount
from ehagym.physics.eha_kernels import _eha_one
from ehagym.physics.jit import njit, prange
from ehagym.scenario.sensors import encoder_position

__all__ = ["FLAGS", "N_CONST", "OBSERVE", "REW", "STEP", "VALS", "env_step", "pack_settings", "plant_outputs"]

#: Rows of ``vals``.
VALS = ("y", "ydot", "e", "x3bar", "y_m", "ydot_m", "p_a_m", "p_b_m", "z1", "x3bar_upper",
        "x3bar_lower", "u", "p_a", "p_b", "cavitation", "end_stop", "x_v")
#: Columns of ``flags``.
FLAGS = ("non_finite", "end_stop", "cavitation", "terminated", "truncated")
#: Columns of ``rew``.
REW = ("tracking", "action", "smoothness", "constraint", "termination", "total")
N_VALS, N_FLAGS, N_REW = len(VALS), len(FLAGS), len(REW)
(V_Y, V_YD, V_E, V_X3, V_YM, V_YDM, V_PAM, V_PBM, V_Z1, V_XU, V_XL, V_U, V_PA, V_PB, V_CAV, V_STOP,
 V_XV) = range(N_VALS)

#: Modes of :func:`env_step`.
STEP, OBSERVE = 0, 1
#: Plants.
EHA, ARM = 0, 1

# scalar settings, packed into one float64 vector ``C`` (see ehagym.envs._core.BatchSim)
(C_MAX_STEPS, C_KC1, C_ERR_SCALE, C_W_TRACK, C_W_ACTION, C_W_SMOOTH, C_W_CONSTR, C_W_BOUND, C_TOL_STOP,
 C_V_IMPACT, C_P_CAV, C_TERM_STOP, C_TERM_CAV, C_INV_N, C_ALPHA, C_ENCODER, C_RES, C_VFILTER, C_PNOISE,
 C_PSTD, C_PRES, C_IDEAL, C_DT, C_TOL, C_NSUB) = range(25)
#: Length of ``C``.
N_CONST = 25


@njit(inline=True)
def _out(xn: NDArray, j: int, plant: int, mounts: NDArray) -> tuple[float, float, float, float, float, float]:
    """Outputs of actuator ``j`` of state ``xn``: ``(y, ydot, p_a, p_b, x_v, q)`` [m, m/s, Pa, Pa, m, rad].

    Single EHA: the state itself (``q = 0``). Arm: the cylinder through its mount (row ``j`` of
    ``mounts``: ``a, b, offset, L_mid``), ``y = L(q) - L_mid``, ``y' = L'(q) q'``.
    """
    return _out_m(xn, j, plant, mounts[j, 0], mounts[j, 1], mounts[j, 2], mounts[j, 3])


@njit(inline=True)
def _out_m(xn: NDArray, j: int, plant: int, a: float, b: float, off: float,
           l_mid: float) -> tuple[float, float, float, float, float, float]:
    """:func:`_out` with actuator ``j``'s mount ``a, b, offset, L_mid`` [m, m, rad, m]."""
    if plant == EHA:
        return xn[0], xn[1], xn[2], xn[3], xn[4], 0.0
    ell, lev, _ = _mount(xn[j], a, b, off)
    return ell - l_mid, lev * xn[2 + j], xn[4 + 3 * j], xn[5 + 3 * j], xn[6 + 3 * j], xn[j]


@njit()
def plant_outputs(x: NDArray, plant: int, mounts: NDArray) -> NDArray:
    """:func:`_out` of every env and actuator: ``(n, 6, na)``, rows ``y, ydot, p_a, p_b, x_v, q``."""
    na = mounts.shape[0]
    out = np.empty((x.shape[0], 6, na))
    for i in range(x.shape[0]):
        for j in range(na):
            r = _out(x[i], j, plant, mounts)
            for c in range(6):
                out[i, c, j] = r[c]
    return out


@njit(inline=True)
def _one(r: int, e: int, mode: int, plant: int, x: NDArray, a_in: NDArray, skip: NDArray, x0: NDArray,
         load_tab: NDArray, P: NDArray, cst: NDArray, st: NDArray, ik: NDArray, ref_tab: NDArray,
         phase: NDArray, s_y: NDArray, s_v: NDArray, noise: NDArray, x_out: NDArray, u_buf: NDArray,
         obs: NDArray, n_clip: NDArray, vals: NDArray, flags: NDArray, rew: NDArray, load: NDArray,
         ref: NDArray, refill: NDArray) -> None:
    """Env ``e`` of the batch, written at row ``r`` of the outputs (see :func:`env_step`).

    Inlined into the loops over envs (:func:`_serial`, :func:`_parallel`): a call per env with
    these arrays would cost an atomic reference count update per array and call.
    """
    # the packs are indexed, never sliced (a view per env would cost reference counting):
    # cst = C | u_max | lo | hi | scale | high | mounts; st = v | hs | a_prev | y_prev | yd_prev;
    # ik = k | ref_k0 | load_k0 (pack_settings, BatchSim)
    na = a_in.shape[1]
    nf = obs.shape[1] // na
    o_u = N_CONST
    o_lo = o_u + na
    o_hi = o_lo + na
    o_sc = o_hi + na
    o_hg = o_sc + nf
    o_m = o_hg + nf
    ns = x.shape[1]
    block = ref_tab.shape[1]
    # the held load over the coming period (sampled at mid-period) and the reference after it
    ahead = 1 if mode == STEP else 0
    lo_off = ik[0, e] - ik[2, e]
    for c in range(load.shape[1]):
        load[r, c] = load_tab[e, lo_off, c]
    re_off = ik[0, e] + ahead - ik[1, e]
    for a_ in range(5):
        for j in range(na):
            ref[r, a_, j] = ref_tab[e, re_off, a_, j]
    # ---- action and physics
    bad = False
    if mode == STEP:
        for j in range(na):
            a = min(max(a_in[e, j], -1.0), 1.0)
            vals[V_U, r, j] = a * cst[o_u + j]
        xin = x0[e] if skip[e] else x[e]
        for j in range(na):
            u_buf[r, j] = 0.0 if skip[e] else vals[V_U, r, j]
            vals[V_U, r, j] = u_buf[r, j]
        xn = x_out[r]
        dt, tol, n_sub = cst[C_DT], cst[C_TOL], int(cst[C_NSUB])
        if plant == EHA:
            _eha_one(xin, u_buf[r, 0], load[r, 0], P[e], dt, n_sub, tol, xn)
        else:
            _arm_one(xin, u_buf[r], load[r], P[e], dt, n_sub, tol, xn)
        for i in range(ns):
            if not math.isfinite(xn[i]):
                bad = True
        if bad:  # keep the last finite state; the episode ends
            for i in range(ns):
                xn[i] = x[e, i]
        ik[0, e] += 1
    else:
        xn = x_out[r]
        for i in range(ns):
            xn[i] = x[e, i]
        for j in range(na):
            vals[V_U, r, j] = st[2, e, j] * cst[o_u + j]
    # ---- outputs, sensors, observation, constraints, termination, reward terms
    stop = False
    cav = False
    s_trk = 0.0
    s_aa = 0.0
    s_dd = 0.0
    s_viol = 0.0
    clipped = 0
    ideal = cst[C_IDEAL] != 0.0
    for j in range(na):
        om = o_m + 4 * j
        y, yd, pa, pb, xv, q = _out_m(xn, j, plant, cst[om], cst[om + 1], cst[om + 2], cst[om + 3])
        if mode == STEP:
            a = min(max(a_in[e, j], -1.0), 1.0)
        else:
            a = st[2, e, j]
        # sensors
        if ideal:
            ym, ydm, pam, pbm = y, yd, pa, pb
        else:
            if cst[C_ENCODER] != 0.0:
                om = o_m + 4 * j
                ym = encoder_position(y, q, plant == ARM, phase[e, j], cst[C_RES], cst[om], cst[om + 1],
                                      cst[om + 2], cst[om + 3])
            else:
                ym = y
            if cst[C_VFILTER] != 0.0:
                if mode == STEP:
                    raw = (ym - s_y[e, j]) / cst[C_DT]
                    s_v[e, j] += cst[C_ALPHA] * (raw - s_v[e, j])
                ydm = s_v[e, j]
            else:
                ydm = yd
            s_y[e, j] = ym
            if cst[C_PNOISE] != 0.0:
                pam = pa + noise[r, j] * cst[C_PSTD]
                pbm = pb + noise[r, na + j] * cst[C_PSTD]
            else:
                pam, pbm = pa, pb
            res = cst[C_PRES]
            if res > 0.0:
                pam = res * np.rint(pam / res)
                pbm = res * np.rint(pbm / res)
        # observation (scaled, clipped to the Box, float32)
        y_d = ref[r, 0, j]
        for f in range(nf):
            if f == 0:
                val = ym
            elif f == 1:
                val = ydm
            elif f == 2:
                val = pam
            elif f == 3:
                val = pbm
            elif f == 4:
                val = xv
            elif f < 10:
                val = ref[r, f - 5, j]
            elif f == 10:
                val = ym - y_d
            else:
                val = a
            z = val / cst[o_sc + f]
            h = cst[o_hg + f]
            if abs(z) > h:
                clipped += 1
            z = min(max(z, -h), h)
            obs[r, j * nf + f] = z
        # true outputs and constraint values
        err = y - y_d
        x3 = pa - st[0, e, j] * pb
        z1 = abs(err) - cst[C_KC1]
        xu = x3 - cst[o_hi + j]
        xl = cst[o_lo + j] - x3
        vals[V_Y, r, j] = y
        vals[V_YD, r, j] = yd
        vals[V_E, r, j] = err
        vals[V_X3, r, j] = x3
        vals[V_YM, r, j] = ym
        vals[V_YDM, r, j] = ydm
        vals[V_PAM, r, j] = pam
        vals[V_PBM, r, j] = pbm
        vals[V_Z1, r, j] = z1
        vals[V_XU, r, j] = xu
        vals[V_XL, r, j] = xl
        vals[V_PA, r, j] = pa
        vals[V_PB, r, j] = pb
        vals[V_CAV, r, j] = cst[C_P_CAV] - min(pa, pb)
        vals[V_STOP, r, j] = abs(y) - st[1, e, j]
        vals[V_XV, r, j] = xv
        if mode == STEP:
            # termination: end-stop impact (penetration, speed into the stop now or just before
            # the contact began), cavitation
            pen = abs(y) - st[1, e, j]
            sg = 1.0 if y > 0.0 else (-1.0 if y < 0.0 else 0.0)
            entered = pen > 0.0 and abs(st[3, e, j]) <= st[1, e, j]
            if (pen > cst[C_TOL_STOP] or (pen > 0.0 and sg * yd > cst[C_V_IMPACT])
                    or (entered and sg * st[4, e, j] > cst[C_V_IMPACT])):
                stop = True
            if min(pa, pb) < cst[C_P_CAV]:
                cav = True
            st[3, e, j] = y
            st[4, e, j] = yd
            # reward sums, left to right over the actuators
            t_trk = min(abs(err) / cst[C_ERR_SCALE], 1.0)
            da = 0.5 * (a - st[2, e, j])
            t_viol = (1.0 if z1 > 0.0 else 0.0) + (1.0 if xu > 0.0 else 0.0) + (1.0 if xl > 0.0 else 0.0)
            if j == 0:
                s_trk, s_aa, s_dd, s_viol = t_trk, a * a, da * da, t_viol
            else:
                s_trk, s_aa, s_dd, s_viol = s_trk + t_trk, s_aa + a * a, s_dd + da * da, s_viol + t_viol
    n_clip[r] = clipped
    # the next step's look-ups must stay inside the tables: flag the env for a refill (1: the
    # reference table from step k + 1, 2: the load table from step k; the caller refills)
    refill[r] = ((1 if ik[0, e] + 1 - ik[1, e] >= block else 0)
                 + (2 if ik[0, e] - ik[2, e] >= load_tab.shape[1] else 0))
    if mode == STEP:
        for j in range(na):
            st[2, e, j] = min(max(a_in[e, j], -1.0), 1.0)
        stop = stop and cst[C_TERM_STOP] != 0.0
        cav = cav and cst[C_TERM_CAV] != 0.0
        term = bad or stop or cav
        flags[0, r] = bad
        flags[1, r] = stop
        flags[2, r] = cav
        flags[3, r] = term
        flags[4, r] = ik[0, e] >= cst[C_MAX_STEPS]
        inv_n = cst[C_INV_N]
        r_track = -cst[C_W_TRACK] * (s_trk * inv_n)
        r_action = -cst[C_W_ACTION] * (s_aa * inv_n)
        r_smooth = -cst[C_W_SMOOTH] * (s_dd * inv_n)
        r_constraint = -cst[C_W_CONSTR] * (s_viol * (inv_n / 3.0))
        r_term = -cst[C_W_BOUND] * max(cst[C_MAX_STEPS] - ik[0, e], 0.0) if term else 0.0
        rew[0, r] = r_track
        rew[1, r] = r_action
        rew[2, r] = r_smooth
        rew[3, r] = r_constraint
        rew[4, r] = r_term
        rew[5, r] = r_track + r_action + r_smooth + r_constraint + r_term


def pack_settings(C: NDArray, u_max: NDArray, lo: NDArray, hi: NDArray, scale: NDArray, high: NDArray,
                  mounts: NDArray) -> NDArray:
    """Return the step's settings as one float64 vector (the step kernel indexes it by offsets).

    In this order: ``C (N_CONST,)``, ``u_max, lo, hi (na,)``, ``scale, high (N_FIELDS,)``,
    ``mounts (na, 4)`` (raveled).
    """
    return np.ascontiguousarray(np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in
                                                (C, u_max, lo, hi, scale, high, mounts)]))


@njit()
def _serial(envs, mode, plant, x, a_in, skip, x0, load_tab, P, cst, st, ik, ref_tab, phase, s_y, s_v,  # noqa: ANN001
            noise, x_out, u_buf, obs, n_clip, vals, flags, rew, load, ref, refill) -> None:
    for r in range(envs.shape[0]):
        _one(r, envs[r], mode, plant, x, a_in, skip, x0, load_tab, P, cst, st, ik, ref_tab, phase, s_y, s_v,
             noise, x_out, u_buf, obs, n_clip, vals, flags, rew, load, ref, refill)


@njit(parallel=True)
def _parallel(envs, mode, plant, x, a_in, skip, x0, load_tab, P, cst, st, ik, ref_tab, phase, s_y, s_v,  # noqa: ANN001
              noise, x_out, u_buf, obs, n_clip, vals, flags, rew, load, ref, refill) -> None:
    for r in prange(envs.shape[0]):
        _one(r, envs[r], mode, plant, x, a_in, skip, x0, load_tab, P, cst, st, ik, ref_tab, phase, s_y, s_v,
             noise, x_out, u_buf, obs, n_clip, vals, flags, rew, load, ref, refill)


def env_step(parallel: bool, *args: object) -> None:
    """Run the step (or observation) kernel over the envs ``args[0]``; ``parallel`` spreads them over threads.

    Arguments after ``parallel``, in order: ``envs (n,) int64`` (which envs; row ``r`` of every
    output belongs to env ``envs[r]``), ``mode`` (:data:`STEP` or :data:`OBSERVE`), ``plant`` (0 EHA,
    1 arm), ``x (N, ns)``, ``a_in (N, na)`` normalized actions, ``skip (N,)`` bool (autoreset rows:
    integrated from ``x0`` with the valve closed), ``x0 (N, ns)``, the load table
    ``(N, block, n_load)`` [N], ``P (N, .)`` packed plants, the settings ``cst``
    (:func:`pack_settings`: ``C (N_CONST,)``, ``u_max, lo, hi (na,)``, ``scale, high (N_FIELDS,)``,
    ``mounts (na, 4)``), the per-env state updated in place ``st (5, N, na)`` (planes ``v, hs``,
    ``a_prev, y_prev, yd_prev``) and ``ik (3, N)`` int64 (``k``, the reference and the load
    tables' first steps), the reference table ``(N, block, 5, na)``, the sensor bank's
    ``phase, y_prev, v (N, na)``, ``noise (n, 2 na)``; outputs (rows of ``envs``) ``x_out (n, ns)``,
    ``u_buf (n, na)``, ``obs (n, na N_FIELDS) float32``, ``n_clip (n,)``, ``vals (N_VALS, n, na)``,
    ``flags (N_FLAGS, n) bool``, ``rew (N_REW, n)``, the held ``load (n, n_load)``, the
    ``reference (n, 5, na)`` observed, and ``refill (n,)`` int: which of the env's tables end before
    its next step (1 reference, 2 load, 3 both; the caller refills them).
    """
    (_parallel if parallel else _serial)(*args)
