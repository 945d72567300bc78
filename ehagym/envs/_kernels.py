"""The environments' step, once: a sequence of compiled stages per control period for a batch of envs.

:func:`env_step` runs, per env, the stages of one control period in this order, each a function
with its own block of the packed settings (:func:`pack_settings`) and, where it needs one, its own
state carried between steps:

=============  ===========================================  =============================================
stage          what it does                                 settings / state
=============  ===========================================  =============================================
action         clip, scale to volts; the valve command's    ``u_max``, dead band, hysteresis, actuation
               actuation delay, hysteresis and dead band    delay / ``a_prev``, the hysteresis output,
                                                            the delay ring
physics        one control period of the plant              ``dt``, ``tol``, ``n_sub`` / the plant state
               (:mod:`ehagym.physics.eha_kernels`,          (with the arm's bench effects: the spool
               :mod:`ehagym.physics.arm_kernels`; with      velocities and the supply pressure after
               effects :mod:`~ehagym.physics.arm_fx_kernels`) its ten entries)
outputs        the plant outputs through the mounts         the mounts
sensors        encoder, velocity filter, pressure noise     the sensor models, measurement delay / the
               and quantization, measurement delay          sensor bank's phase, previous position and
                                                            filtered velocity, the measurement ring
observation    scaled, clipped float32 fields, encoded      per field its signal, scale and bound
               from :data:`ehagym.envs.layout.FIELDS`
constraints    ``z1``, ``x3bar`` bounds, end stop,          ``k_c1``, bounds, end-stop and cavitation
and            cavitation; the termination flags            limits / the area ratio and half stroke, the
termination                                                 previous position and velocity
reward         the reward terms and their sum               the weights
=============  ===========================================  =============================================

The single env is a batch of one; the vector env is a batch of N; with ``mode=OBSERVE`` the same
kernel only observes (after a reset: no physics, no filter update, no reward). Envs are
independent, so the parallel variant (numba ``prange`` over envs) gives bit for bit the serial
result. The action stage's delay, hysteresis and dead band and the sensors' measurement delay are
off unless set (:class:`ehagym.scenario.effects.EffectsConfig`); off, they leave every number as
the plain stages give it.

Layouts (``na`` actuators, ``N_FIELDS`` observation fields per actuator, :mod:`ehagym.envs.layout`):

``vals (N_VALS, n, na)`` float64, planes :data:`VALS` (true outputs, measured signals, constraint
values, the commanded voltage); ``flags (N_FLAGS, n)`` bool, rows :data:`FLAGS`;
``rew (N_REW, n)`` float64, rows :data:`REW` (the reward terms and their sum). Each plane / row
is C-contiguous, so the info entries are views of them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ehagym.envs import layout
from ehagym.physics.arm_equations import _arm_one, _mount
from ehagym.physics.arm_fx_kernels import _arm_one_fx
from ehagym.physics.eha_kernels import _eha_one
from ehagym.physics.jit import njit, prange
from ehagym.scenario.sensors import encoder_position

__all__ = [
    "FLAGS", "OBSERVE", "REW", "SIGNALS", "STEP", "VALS", "env_step", "pack_settings", "plant_outputs",
    "ring_width",
]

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
#: Plants: the single EHA, the arm, the arm with its bench effects (:mod:`ehagym.physics.effects`).
EHA, ARM, ARM_FX = 0, 1, 2

#: Signals an observation field can show, by the field names of :data:`ehagym.envs.layout.FIELDS`:
#: the measured position, velocity and pressures, the spool position, the reference's five rows,
#: the measured error and the previous action.
SIGNALS = ("y", "ydot", "p_a", "p_b", "x_v", "y_d", "yd_1", "yd_2", "yd_3", "yd_4", "e", "u_prev")
S_YM, S_YDM, S_PAM, S_PBM, S_XV, S_REF0, S_E = 0, 1, 2, 3, 4, 5, 10

# ---- packed settings: a header of block offsets, then one block per stage -------------------------
(H_ACT, H_PHY, H_SEN, H_OBS, H_TRM, H_REW) = range(6)
N_HEAD = 6
# action block: u_max (na), then these
A_DB, A_HYS, A_DELAY = range(3)
# physics block: dt, tol, n_sub, then the mounts (na x 4)
P_DT, P_TOL, P_NSUB, P_MOUNTS = range(4)
# sensor block: these, then the mounts (na x 4)
(S_IDEAL, S_ENCODER, S_RES, S_VFILTER, S_ALPHA, S_PNOISE, S_PSTD, S_PRES, S_DELAY, S_DT,
 S_MOUNTS) = range(11)
# observation block: the signal of each field (nf), its scale (nf), its bound (nf)
# termination block: these, then lo (na), hi (na)
T_KC1, T_TOL_STOP, T_V_IMPACT, T_P_CAV, T_TERM_STOP, T_TERM_CAV, T_MAX_STEPS, T_BOUNDS = range(8)
# reward block
R_ERR_SCALE, R_W_TRACK, R_W_ACTION, R_W_SMOOTH, R_W_CONSTR, R_W_BOUND, R_INV_N, R_MAX_STEPS = range(8)

# the per-env planes of ``st (5, N, na)``: the action stage's previous action, the termination
# stage's area ratio, half stroke and previous position and velocity
ST_V, ST_HS, ST_APREV, ST_YPREV, ST_YDPREV = range(5)


def ring_width(actuation_delay: int, measurement_delay: int) -> int:
    """Entries per env and actuator of the stages' ring state ``ring (N, na, width)``.

    The action stage's hysteresis output and its ``actuation_delay`` past commands, then the
    sensor stage's primed flag and its ``measurement_delay`` past readings of four signals.
    """
    return 1 + int(actuation_delay) + 1 + 4 * int(measurement_delay)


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


# ---- stages -------------------------------------------------------------------------------------
# Each stage is inlined into the loops over envs (:func:`_serial`, :func:`_parallel`): a call per env
# with these arrays would cost an atomic reference count update per array and call. The packs are
# indexed, never sliced (a view per env would cost reference counting).
@njit(inline=True)
def _action(r: int, e: int, skip: bool, a_in: NDArray, cst: NDArray, st: NDArray, ring: NDArray,
            k: int, vals: NDArray, u_buf: NDArray) -> None:
    """Action stage: the commanded voltage into ``vals[V_U]``, the voltage the valve gets into ``u_buf``.

    The command is the clipped action times ``u_max`` (0 V on an autoreset row). Then, each off
    at 0: the actuation delay (the command of ``delay`` periods before), the hysteresis (a play of
    width ``h`` [V]: the output moves only once the input leaves ``[out - h/2, out + h/2]``) and
    the dead band (``db`` [V]: zero within ``+-db``, shifted by ``db`` outside).
    """
    o = int(cst[H_ACT])
    na = a_in.shape[1]
    o_eff = o + na
    delay = int(cst[o_eff + A_DELAY])
    hys = cst[o_eff + A_HYS]
    db = cst[o_eff + A_DB]
    for j in range(na):
        a = min(max(a_in[e, j], -1.0), 1.0)
        vals[V_U, r, j] = a * cst[o + j]
        u = 0.0 if skip else vals[V_U, r, j]
        vals[V_U, r, j] = u
        if skip:
            u_buf[r, j] = u
            continue
        if delay > 0:
            slot = 1 + k % delay
            u, ring[e, j, slot] = ring[e, j, slot], u
        if hys > 0.0:
            out = ring[e, j, 0]
            if u > out + 0.5 * hys:
                out = u - 0.5 * hys
            elif u < out - 0.5 * hys:
                out = u + 0.5 * hys
            ring[e, j, 0] = out
            u = out
        if db > 0.0:
            u = u - db if u > db else (u + db if u < -db else 0.0)
        u_buf[r, j] = u


@njit(inline=True)
def _physics(r: int, e: int, plant: int, x: NDArray, x0: NDArray, skip: bool, u_buf: NDArray, load: NDArray,
             P: NDArray, cst: NDArray, x_out: NDArray) -> bool:
    """Physics stage: one control period into ``x_out[r]``; False if it left the finite states.

    A non-finite result keeps the last finite state (the episode ends).
    """
    o = int(cst[H_PHY])
    ns = x.shape[1]
    xin = x0[e] if skip else x[e]
    xn = x_out[r]
    dt, tol, n_sub = cst[o + P_DT], cst[o + P_TOL], int(cst[o + P_NSUB])
    if plant == EHA:
        _eha_one(xin, u_buf[r, 0], load[r, 0], P[e], dt, n_sub, tol, xn)
    elif plant == ARM:
        _arm_one(xin, u_buf[r], load[r], P[e], dt, n_sub, tol, xn)
    else:
        _arm_one_fx(xin, u_buf[r], load[r], P[e], dt, n_sub, tol, xn)
    bad = False
    for i in range(ns):
        if not math.isfinite(xn[i]):
            bad = True
    if bad:
        for i in range(ns):
            xn[i] = x[e, i]
    return not bad


@njit(inline=True)
def _sense(r: int, e: int, j: int, mode: int, plant: int, y: float, yd: float, pa: float, pb: float, q: float,
           cst: NDArray, phase: NDArray, s_y: NDArray, s_v: NDArray, noise: NDArray, ring: NDArray,
           k: int) -> tuple[float, float, float, float]:
    """Sensor stage of actuator ``j``: the measured ``(y, ydot, p_a, p_b)`` [m, m/s, Pa, Pa].

    The encoder, the velocity filter (updated on a step, not on an observation), the pressure
    noise and quantization (:mod:`ehagym.scenario.sensors`); then the measurement delay: the
    readings of ``delay`` periods before (the ring is primed with the first reading).
    """
    o = int(cst[H_SEN])
    if cst[o + S_IDEAL] != 0.0:
        ym, ydm, pam, pbm = y, yd, pa, pb
    else:
        if cst[o + S_ENCODER] != 0.0:
            om = o + S_MOUNTS + 4 * j
            ym = encoder_position(y, q, plant != EHA, phase[e, j], cst[o + S_RES], cst[om], cst[om + 1],
                                  cst[om + 2], cst[om + 3])
        else:
            ym = y
        if cst[o + S_VFILTER] != 0.0:
            if mode == STEP:
                raw = (ym - s_y[e, j]) / cst[o + S_DT]
                s_v[e, j] += cst[o + S_ALPHA] * (raw - s_v[e, j])
            ydm = s_v[e, j]
        else:
            ydm = yd
        s_y[e, j] = ym
        if cst[o + S_PNOISE] != 0.0:
            na = phase.shape[1]
            pam = pa + noise[r, j] * cst[o + S_PSTD]
            pbm = pb + noise[r, na + j] * cst[o + S_PSTD]
        else:
            pam, pbm = pa, pb
        res = cst[o + S_PRES]
        if res > 0.0:
            pam = res * np.rint(pam / res)
            pbm = res * np.rint(pbm / res)
    delay = int(cst[o + S_DELAY])
    if delay > 0:
        base = ring.shape[2] - 4 * delay
        if ring[e, j, base - 1] == 0.0:  # not primed: every past reading is this one
            for s in range(delay):
                ring[e, j, base + 4 * s] = ym
                ring[e, j, base + 4 * s + 1] = ydm
                ring[e, j, base + 4 * s + 2] = pam
                ring[e, j, base + 4 * s + 3] = pbm
            ring[e, j, base - 1] = 1.0
        if mode == STEP:
            c = base + 4 * (k % delay)
            ym, ring[e, j, c] = ring[e, j, c], ym
            ydm, ring[e, j, c + 1] = ring[e, j, c + 1], ydm
            pam, ring[e, j, c + 2] = ring[e, j, c + 2], pam
            pbm, ring[e, j, c + 3] = ring[e, j, c + 3], pbm
        else:
            c = base + 4 * (k % delay)
            ym, ydm, pam, pbm = ring[e, j, c], ring[e, j, c + 1], ring[e, j, c + 2], ring[e, j, c + 3]
    return ym, ydm, pam, pbm


@njit(inline=True)
def _signal(s: int, ym: float, ydm: float, pam: float, pbm: float, xv: float, ref: NDArray, r: int, j: int,
            a: float) -> float:
    """The value of signal ``s`` (:data:`SIGNALS`) of actuator ``j``."""
    if s == S_YM:
        return ym
    if s == S_YDM:
        return ydm
    if s == S_PAM:
        return pam
    if s == S_PBM:
        return pbm
    if s == S_XV:
        return xv
    if s < S_E:
        return ref[r, s - S_REF0, j]
    if s == S_E:
        return ym - ref[r, 0, j]
    return a


@njit(inline=True)
def _observe(r: int, j: int, nf: int, ym: float, ydm: float, pam: float, pbm: float, xv: float, ref: NDArray,
             a: float, cst: NDArray, obs: NDArray) -> int:
    """Observation stage of actuator ``j``: its fields scaled and clipped into ``obs``; returns the clips."""
    o = int(cst[H_OBS])
    clipped = 0
    for f in range(nf):
        val = _signal(int(cst[o + f]), ym, ydm, pam, pbm, xv, ref, r, j, a)
        z = val / cst[o + nf + f]
        h = cst[o + 2 * nf + f]
        if abs(z) > h:
            clipped += 1
        z = min(max(z, -h), h)
        obs[r, j * nf + f] = z
    return clipped


@njit(inline=True)
def _constrain(r: int, e: int, j: int, mode: int, y: float, yd: float, pa: float, pb: float, y_d: float,
               cst: NDArray, st: NDArray, vals: NDArray) -> tuple[float, float, float, float, bool, bool]:
    """Constraint and termination stage of actuator ``j``: the constraint values into ``vals``.

    Returns ``(err, z1, x3bar_upper, x3bar_lower, stop, cav)``. On a step it also detects an
    end-stop impact (penetration beyond the tolerance, or speed into the stop now or just before
    the contact began) and cavitation, and keeps the position and velocity for the next step.
    """
    o = int(cst[H_TRM])
    na = st.shape[2]
    err = y - y_d
    x3 = pa - st[ST_V, e, j] * pb
    z1 = abs(err) - cst[o + T_KC1]
    xu = x3 - cst[o + T_BOUNDS + na + j]
    xl = cst[o + T_BOUNDS + j] - x3
    vals[V_E, r, j] = err
    vals[V_X3, r, j] = x3
    vals[V_Z1, r, j] = z1
    vals[V_XU, r, j] = xu
    vals[V_XL, r, j] = xl
    vals[V_CAV, r, j] = cst[o + T_P_CAV] - min(pa, pb)
    vals[V_STOP, r, j] = abs(y) - st[ST_HS, e, j]
    stop = False
    cav = False
    if mode == STEP:
        pen = abs(y) - st[ST_HS, e, j]
        sg = 1.0 if y > 0.0 else (-1.0 if y < 0.0 else 0.0)
        entered = pen > 0.0 and abs(st[ST_YPREV, e, j]) <= st[ST_HS, e, j]
        v_imp = cst[o + T_V_IMPACT]
        if (pen > cst[o + T_TOL_STOP] or (pen > 0.0 and sg * yd > v_imp)
                or (entered and sg * st[ST_YDPREV, e, j] > v_imp)):
            stop = True
        if min(pa, pb) < cst[o + T_P_CAV]:
            cav = True
        st[ST_YPREV, e, j] = y
        st[ST_YDPREV, e, j] = yd
    return err, z1, xu, xl, stop, cav


@njit(inline=True)
def _reward(r: int, e: int, term: bool, s_trk: float, s_aa: float, s_dd: float, s_viol: float, k: int,
            cst: NDArray, rew: NDArray) -> None:
    """Reward stage: the terms (means over the actuators of the sums given) and their total into ``rew``."""
    o = int(cst[H_REW])
    inv_n = cst[o + R_INV_N]
    r_track = -cst[o + R_W_TRACK] * (s_trk * inv_n)
    r_action = -cst[o + R_W_ACTION] * (s_aa * inv_n)
    r_smooth = -cst[o + R_W_SMOOTH] * (s_dd * inv_n)
    r_constraint = -cst[o + R_W_CONSTR] * (s_viol * (inv_n / 3.0))
    r_term = -cst[o + R_W_BOUND] * max(cst[o + R_MAX_STEPS] - k, 0.0) if term else 0.0
    rew[0, r] = r_track
    rew[1, r] = r_action
    rew[2, r] = r_smooth
    rew[3, r] = r_constraint
    rew[4, r] = r_term
    rew[5, r] = r_track + r_action + r_smooth + r_constraint + r_term


@njit(inline=True)
def _tables(r: int, e: int, mode: int, load_tab: NDArray, ref_tab: NDArray, ik: NDArray, load: NDArray,
            ref: NDArray) -> None:
    """The held load over the coming period (sampled at mid-period) and the reference after it."""
    na = ref.shape[2]
    ahead = 1 if mode == STEP else 0
    lo_off = ik[0, e] - ik[2, e]
    for c in range(load.shape[1]):
        load[r, c] = load_tab[e, lo_off, c]
    re_off = ik[0, e] + ahead - ik[1, e]
    for a_ in range(5):
        for j in range(na):
            ref[r, a_, j] = ref_tab[e, re_off, a_, j]


@njit(inline=True)
def _one(r: int, e: int, mode: int, plant: int, x: NDArray, a_in: NDArray, skip: NDArray, x0: NDArray,
         load_tab: NDArray, P: NDArray, cst: NDArray, st: NDArray, ring: NDArray, ik: NDArray,
         ref_tab: NDArray, phase: NDArray, s_y: NDArray, s_v: NDArray, noise: NDArray, x_out: NDArray,
         u_buf: NDArray, obs: NDArray, n_clip: NDArray, vals: NDArray, flags: NDArray, rew: NDArray,
         load: NDArray, ref: NDArray, refill: NDArray) -> None:
    """Env ``e`` of the batch, written at row ``r`` of the outputs: the stages in order (:func:`env_step`)."""
    na = a_in.shape[1]
    nf = obs.shape[1] // na
    ns = x.shape[1]
    _tables(r, e, mode, load_tab, ref_tab, ik, load, ref)
    ok = True
    k = ik[0, e]
    if mode == STEP:
        _action(r, e, skip[e], a_in, cst, st, ring, k, vals, u_buf)
        ok = _physics(r, e, plant, x, x0, skip[e], u_buf, load, P, cst, x_out)
        ik[0, e] += 1
    else:
        for i in range(ns):
            x_out[r, i] = x[e, i]
        for j in range(na):
            vals[V_U, r, j] = st[ST_APREV, e, j] * cst[int(cst[H_ACT]) + j]
    xn = x_out[r]
    om = int(cst[H_PHY]) + P_MOUNTS
    stop = False
    cav = False
    s_trk = 0.0
    s_aa = 0.0
    s_dd = 0.0
    s_viol = 0.0
    clipped = 0
    for j in range(na):
        m = om + 4 * j
        y, yd, pa, pb, xv, q = _out_m(xn, j, plant, cst[m], cst[m + 1], cst[m + 2], cst[m + 3])
        a = min(max(a_in[e, j], -1.0), 1.0) if mode == STEP else st[ST_APREV, e, j]
        ym, ydm, pam, pbm = _sense(r, e, j, mode, plant, y, yd, pa, pb, q, cst, phase, s_y, s_v, noise, ring,
                                   k)
        clipped += _observe(r, j, nf, ym, ydm, pam, pbm, xv, ref, a, cst, obs)
        err, z1, xu, xl, stop_j, cav_j = _constrain(r, e, j, mode, y, yd, pa, pb, ref[r, 0, j], cst, st, vals)
        vals[V_Y, r, j] = y
        vals[V_YD, r, j] = yd
        vals[V_YM, r, j] = ym
        vals[V_YDM, r, j] = ydm
        vals[V_PAM, r, j] = pam
        vals[V_PBM, r, j] = pbm
        vals[V_PA, r, j] = pa
        vals[V_PB, r, j] = pb
        vals[V_XV, r, j] = xv
        if mode == STEP:
            stop = stop or stop_j
            cav = cav or cav_j
            # the reward's sums, left to right over the actuators
            t_trk = min(abs(err) / cst[int(cst[H_REW]) + R_ERR_SCALE], 1.0)
            da = 0.5 * (a - st[ST_APREV, e, j])
            t_viol = (1.0 if z1 > 0.0 else 0.0) + (1.0 if xu > 0.0 else 0.0) + (1.0 if xl > 0.0 else 0.0)
            if j == 0:
                s_trk, s_aa, s_dd, s_viol = t_trk, a * a, da * da, t_viol
            else:
                s_trk, s_aa, s_dd, s_viol = s_trk + t_trk, s_aa + a * a, s_dd + da * da, s_viol + t_viol
    n_clip[r] = clipped
    # the next step's look-ups must stay inside the tables: flag the env for a refill (1: the
    # reference table from step k + 1, 2: the load table from step k; the caller refills)
    block = ref_tab.shape[1]
    refill[r] = ((1 if ik[0, e] + 1 - ik[1, e] >= block else 0)
                 + (2 if ik[0, e] - ik[2, e] >= load_tab.shape[1] else 0))
    if mode == STEP:
        for j in range(na):
            st[ST_APREV, e, j] = min(max(a_in[e, j], -1.0), 1.0)
        o = int(cst[H_TRM])
        stop = stop and cst[o + T_TERM_STOP] != 0.0
        cav = cav and cst[o + T_TERM_CAV] != 0.0
        term = not ok or stop or cav
        flags[0, r] = not ok
        flags[1, r] = stop
        flags[2, r] = cav
        flags[3, r] = term
        flags[4, r] = ik[0, e] >= cst[o + T_MAX_STEPS]
        _reward(r, e, term, s_trk, s_aa, s_dd, s_viol, ik[0, e], cst, rew)


def pack_settings(action: NDArray, physics: NDArray, sensors: NDArray, termination: NDArray,
                  reward: NDArray) -> NDArray:
    """Return the stages' settings as one float64 vector: a header of block offsets, then the blocks.

    ``action``: ``u_max (na)``, dead band [V], hysteresis [V], actuation delay [periods];
    ``physics``: ``dt`` [s], ``tol``, ``n_sub``, the mounts ``(na, 4)`` raveled; ``sensors``: the
    ``S_*`` entries, then the mounts; ``termination``: the ``T_*`` entries, then the ``x3bar``
    bounds ``lo (na)``, ``hi (na)`` [Pa]; ``reward``: the ``R_*`` entries. The observation block
    is generated from :data:`ehagym.envs.layout.FIELDS`: each field's signal (:data:`SIGNALS`,
    by name), scale and bound.
    """
    obs = np.concatenate([[SIGNALS.index(name) for name in layout.NAMES], layout.SCALE, layout.HIGH])
    blocks = [np.ravel(np.asarray(b, dtype=float))
              for b in (action, physics, sensors, obs, termination, reward)]
    starts = np.cumsum([N_HEAD] + [len(b) for b in blocks[:-1]])
    return np.ascontiguousarray(np.concatenate([starts.astype(float)] + blocks))


@njit()
def _serial(envs, mode, plant, x, a_in, skip, x0, load_tab, P, cst, st, ring, ik, ref_tab, phase, s_y,  # noqa: ANN001
            s_v, noise, x_out, u_buf, obs, n_clip, vals, flags, rew, load, ref, refill) -> None:
    for r in range(envs.shape[0]):
        _one(r, envs[r], mode, plant, x, a_in, skip, x0, load_tab, P, cst, st, ring, ik, ref_tab, phase, s_y,
             s_v, noise, x_out, u_buf, obs, n_clip, vals, flags, rew, load, ref, refill)


@njit(parallel=True)
def _parallel(envs, mode, plant, x, a_in, skip, x0, load_tab, P, cst, st, ring, ik, ref_tab, phase, s_y,  # noqa: ANN001
              s_v, noise, x_out, u_buf, obs, n_clip, vals, flags, rew, load, ref, refill) -> None:
    for r in prange(envs.shape[0]):
        _one(r, envs[r], mode, plant, x, a_in, skip, x0, load_tab, P, cst, st, ring, ik, ref_tab, phase, s_y,
             s_v, noise, x_out, u_buf, obs, n_clip, vals, flags, rew, load, ref, refill)


def env_step(parallel: bool, *args: object) -> None:
    """Run the stages of one period (or the observation) over the envs ``args[0]``; ``parallel`` spreads them.

    Arguments after ``parallel``, in order: ``envs (n,) int64`` (which envs; row ``r`` of every
    output belongs to env ``envs[r]``), ``mode`` (:data:`STEP` or :data:`OBSERVE`), ``plant`` (0 EHA,
    1 arm), ``x (N, ns)``, ``a_in (N, na)`` normalized actions, ``skip (N,)`` bool (autoreset rows:
    integrated from ``x0`` with the valve closed), ``x0 (N, ns)``, the load table
    ``(N, block, n_load)`` [N], ``P (N, .)`` packed plants, the settings ``cst``
    (:func:`pack_settings`), the per-env stage state updated in place ``st (5, N, na)`` (planes
    ``ST_*``), ``ring (N, na, ring_width)`` (:func:`ring_width`) and ``ik (3, N)`` int64 (``k``, the
    reference and the load tables' first steps), the reference table ``(N, block, 5, na)``, the
    sensor bank's ``phase, y_prev, v (N, na)``, ``noise (n, 2 na)``; outputs (rows of ``envs``)
    ``x_out (n, ns)``, ``u_buf (n, na)`` (the voltage the valve got), ``obs (n, na N_FIELDS) float32``,
    ``n_clip (n,)``, ``vals (N_VALS, n, na)``, ``flags (N_FLAGS, n) bool``, ``rew (N_REW, n)``, the
    held ``load (n, n_load)``, the ``reference (n, 5, na)`` observed, and ``refill (n,)`` int: which
    of the env's tables end before its next step (1 reference, 2 load, 3 both; the caller refills
    them).
    """
    (_parallel if parallel else _serial)(*args)
