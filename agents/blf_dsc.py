"""The paper's state-constrained controller (BLF-DSC), section III, eqs. (7)-(17).

Per control period, in this order (all signals in the controller's units, :mod:`agents.blocks`):

1. measurements -> ``x1..x5``, ``x3bar = x3 - v x4``; the disturbance observer (8)-(9) gives
   ``d_hat``;
2. ``z1 = x1 - y_d`` (11); ``beta_1`` (17); dynamic surface 1 (14) gives ``alpha_1``, ``S_1``,
   ``alpha_1_dot = -S_1 / tau_1``;
3. ``z2 = x2 - alpha_1``; ``beta_2`` (17); surface 2; ``alpha_2`` bounded (Remark 6);
4. ``z3 = x3bar - alpha_2``; the barrier ``(-k_a, k_b)`` of ``z3`` (12); ``beta_3`` (17); surface 3;
5. ``z4 = x4bar - alpha_3``; ``u`` (17);
6. the projected adaptive laws (15)-(16) advance ``theta_hat``.

With Lyapunov weights ``W1, W3, W4`` on the ``z1``, ``z3`` and ``z4`` terms of (18) and the
barrier normalization ``n`` (``n1 = k_c1^2``, ``n3 = k^2`` when ``normalize_barriers``, else 1),
``phi_1 = (k_c1^2 - z1^2) / n1``, ``mu_1 = 1 / phi_1``, ``phi_3 = (k^2 - z3^2) / n3``,
``mu_3 = 1 / phi_3``, the law is (17) with its coupling terms weighted as the weighted (18)
requires::

    beta_1 = -k1 phi_1 z1 + yd_dot - sigma1 phi_1 / (2 z1)
    beta_2 = -(k2 z2 + W1 mu_1 z1 + f21 + th1 f22 + d_hat - alpha_1_dot
               - (sigma2 + sigma3) / (2 z2) - K_d |f22| sigma4 / (2 z2)) / g2
    beta_3 = -(phi_3 g2 z2 / W3 + th2 f31 + th3 f32 - alpha_2_dot + k3 phi_3 z3
               - phi_3 sigma5 / (2 z3)) / (th4 g3)
    u      = -(k4 z4 + (W3 / W4) mu_3 th4 g3 z3 + f4 - alpha_3_dot) / g4
    th1' = Proj(z2 f22 / k_th1),  th_i' = Proj(W3 mu_3 r_i z3 / k_thi), r = (f31, f32, g3 x4bar)

``W1 = W3 = W4 = 1`` and ``normalize_barriers = False`` is (17) as printed; ``1 / z`` is
replaced by the bounded :func:`agents.blocks.reg_inv`. Every deviation is in
``docs/controllers.md``.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field
from pydantic.dataclasses import dataclass

from agents.base import Law, Reproduction, declare
from agents.blocks import (
    LENGTH_UNITS,
    PRESSURE_UNITS,
    BacksteppingConfig,
    BacksteppingKnobs,
    Pos,
    model_params,
    strict_feedback_constants,
)
from agents.kernels import (
    N_SF,
    NF,
    SF_G2,
    SF_G4,
    SF_INV_M,
    SF_INV_TSV,
    SF_KM,
    SF_LS,
    SF_PS,
    SF_V,
    begin_row,
    blf_asym,
    blf_sym,
    consistent_theta3,
    measurements,
    njit,
    normalized,
    observer_update,
    pmax,
    pmin,
    pressure_terms,
    projected_update,
    reg_inv,
    surface_update,
)
from agents.law import CONFIG_CFG, P_A, P_B, U_PREV, X_V, Y_D, YD1, YDOT, ActuatorController, Y

__all__ = ["BLFDSCConfig", "BLFDSCController", "blf_dsc", "blf_dsc_bench", "blf_dsc_kernel", "blf_dsc_paper",
           "blf_dsc_plain"]

NonNeg = Annotated[float, Field(ge=0.0, le=1e12)]
Big = Annotated[float, Field(gt=0.0, le=1e30)]
Theta = tuple[float, float, float, float]


@dataclass(config=CONFIG_CFG)
class BLFDSCConfig(BacksteppingConfig):
    """Configuration of :class:`BLFDSCController` (see ``configs/controllers/blf_dsc_*.yaml``).

    Attributes
    ----------
    length_unit, pressure_unit : str
        Controller unit system (``m``/``mm``; ``Pa``/``bar``/``MPa``).
    k1, k2, k3, k4 : float
        Control gains of (17), in the controller's units.
    W1, W3, W4 : float
        Lyapunov weights of the ``z1``, ``z3``, ``z4`` terms of (18) (paper: 1).
    normalize_barriers : bool
        Scale the BLFs by ``k^2`` (``V = k^2/2 ln(k^2/(k^2-z^2))``, which tends to ``z^2/2``), so
        gains mean the same for any barrier width (paper: False).
    k_c1 : float or None
        Position-error barrier [m]; None takes the env's ``k_c1``.
    barrier_z3 : str
        ``"paper"``: constant ``k_a1 = (v+1) p_s - p_r``, ``k_b1 = p_s - (v+1) p_r`` of (12).
        ``"bounds"``: ``k_a = alpha_2 - lo``, ``k_b = hi - alpha_2`` with ``(lo, hi)`` the load-
        pressure bounds, so that ``-k_a < z3 < k_b`` is ``lo < x3bar < hi`` (without
        ``alpha2_bound: bounds`` each is kept at least 1 % of ``hi - lo``).
    alpha2_bound : str
        Remark 6: ``"paper"`` keeps ``alpha_2`` in ``(p_r, p_s)`` as printed; ``"bounds"`` keeps it
        ``alpha2_margin`` inside the load-pressure bounds; ``"none"``.
    alpha2_margin : float
        Fraction of the bound range kept between ``alpha_2`` and each bound.
    barrier_floor : float
        Smallest ``(k^2 - z^2) / k^2`` used in the barrier terms (a sampled state past a barrier).
    K_d : float
        Observer gain [1/s] of (8).
    do_init : str
        ``"zero"``: ``xi(0) = x_2(0)``, so ``d_hat(0) = 0``; ``"rest"``: ``d_hat(0)`` balances the
        measured load pressure of an actuator at rest.
    adapt : bool
        Run the adaptive laws (15); False keeps ``theta_hat = theta0``.
    theta_init : str
        ``"config"``: ``theta_hat(0) = theta0``. ``"measured"``: ``theta_hat_2..4(0)`` moved from
        ``theta0`` (within the projection bounds, along the adaptive law's metric
        ``diag(1 / k_theta)``) so that the model's load-pressure rate at the first measurement is
        zero, ``theta_2 f31 + theta_3 f32 + theta_4 g3 x4bar = 0`` (the plant starts with its
        chamber flows balanced, as ``do_init: rest`` takes its acceleration as zero); see
        :func:`agents.kernels.consistent_theta3`.
    theta_init_metric : str
        Metric of that correction: ``"adaptation"``, ``diag(1 / k_theta)``; ``"relative"``,
        ``diag(theta0_i^2)`` (equal relative changes, as QLF-DOB's).
    anti_windup : bool
        Freeze the observer (``d_hat`` held) and the adaptive laws while the loop is saturated:
        the valve command at ``u_max`` or the applied input (the observation's ``u_prev``)
        differing from the last command by more than 1 % of ``u_max`` (an actuator limit
        downstream), ``beta_2`` clipped by Remark 6's bound, or ``x3bar`` outside the
        load-pressure bounds (also when ``beta_3`` is clipped by ``beta3_bound``).
    anti_windup_on : str
        ``"all"``: every condition above; ``"input"``: only the input ones (the valve command at
        ``u_max`` or the applied input differing from it); ``"adaptation"``: the input ones, and
        only the adaptive laws are frozen (the observer runs on: it sees the measured pressure,
        not the command, so it does not wind up); ``"valve_alpha2"``: the input ones and
        ``beta_2`` clipped.
    beta3_bound : str
        Saturation of the spool virtual control by the load-pressure bounds ``(lo', hi')`` (the
        env's bounds ``beta3_margin`` of their range inside). ``"rate"``: always kept where the
        model's load-pressure rate points back inside, ``gamma (lo' - x3bar) <= theta_2 f31 +
        theta_3 f32 + theta_4 g3 beta_3 <= gamma (hi' - x3bar)``, and past a bound it may not
        open towards it (``beta_3 <= 0`` above ``hi'``, ``>= 0`` below ``lo'``). ``"bounds"``:
        the same rate bound applied only while ``x3bar`` is past a bound; ``"closed"``: as
        ``"bounds"`` with the ``beta_3 <= 0`` / ``>= 0`` cap past the bound; ``"none"``.
    past_barrier : str
        ``"floor"``: a sampled ``z3`` at or past its barrier weights every barrier term with the
        floor, ``phi_3 = barrier_floor``, the ``k3`` feedback of ``beta_3`` included (1/20 of its
        weight at 0.05). ``"feedback"``: the ``k3`` feedback there keeps its full weight
        (``k3 z3`` with ``phi_3 = 1``) while the other barrier terms keep the floor.
    past_barrier_z1 : str
        The same choice for the position barrier: ``"floor"`` weights ``k1`` with the floor past
        ``k_c1``; ``"feedback"`` keeps ``beta_1 = -k1 z1 + yd_dot`` there.
    beta3_transient : float or None
        With ``beta3_bound`` set: that bound acts only during this long [s] after the start (and,
        with ``beta3_transient_on: start_saturation``, after each saturated period); None: always.
    beta3_transient_on : str
        ``"start"`` or ``"start_saturation"`` (see ``beta3_transient``).
    residual_tau : float or None
        With ``theta_init: measured``: the part of the first sample's model load-pressure rate
        error the bounded estimates cannot absorb is added to ``beta_3``'s feedforward and decays
        with this time constant [s] (None: not used).
    beta3_rate : float or None
        The rate ``gamma`` [1/s] of that set, ``gamma (lo - x3bar) <= ... <= gamma (hi - x3bar)``
        (None: ``k3``).
    k_theta : tuple of 4 floats
        Adaptation gains ``k_theta_i`` of (15) (units: see docs/controllers.md).
    theta0, theta_min, theta_max : tuple of 4 floats
        Initial estimates and projection bounds, SI (paper values).
    sigma : tuple of 5 floats
        ``sigma_1..sigma_5`` of (17); 0 drops a term.
    sigma_eps : tuple of 3 floats
        Regularization of ``1/(2 z_i)`` for ``z1, z2, z3`` [L, L/s, P].
    tau : tuple of 3 floats
        Dynamic-surface time constants [s] of (14).
    dsc_discretization : str
        ``"foh"`` or ``"zoh"`` (see :func:`agents.kernels.surface_update`).
    s_sign_printed : bool
        Use the ``S_i = beta_i - alpha_i`` line of (17) in the ``+S_i / tau_i`` terms (the sign that
        contradicts (14)): the filter derivatives then enter with the wrong sign.
    tanh_k : float
        Smoothed-sign slope of Remark 3 [1/m].
    f32_printed : bool
        Use ``f32`` with ``(h1 + h2)`` as printed.
    sqrt_floor : float
        Smallest pressure drop under the square roots of ``g3`` [Pa]. The tuned configs set 1 bar:
        near the model's nominal supply pressure the model's valve gain then does not collapse
        (the plant's supply is uncertain by +-2 bar), so ``beta_3`` does not open the spool wide
        as a chamber approaches the nominal supply (docs/controllers.md).
    m_model : float or None
        Moving mass ``m`` [kg] of the controller's eq. (6)/(7) model (``g2 = A_a / m``,
        ``f22 = -x2 / m``, ``K / m``); None takes the nominal actuator parameters' ``m`` (the
        paper's reading; on the arm ``m_1f`` / ``m_2f``). On the arm the configs set the reflected
        inertia at mid-stroke of the nominal arm (:func:`agents.base.arm_reflected_masses`).
    """

    normalize_barriers: bool = False
    k_c1: Annotated[float, Field(gt=0.0, le=1.0)] | None = None
    barrier_z3: Literal["paper", "bounds"] = "paper"
    alpha2_bound: Literal["paper", "bounds", "none"] = "paper"
    alpha2_margin: Annotated[float, Field(ge=0.0, lt=0.5)] = 0.02
    barrier_floor: Annotated[float, Field(gt=0.0, lt=1.0)] = 1e-3
    K_d: NonNeg = 100.0
    do_init: Literal["zero", "rest"] = "zero"
    adapt: bool = True
    theta_init: Literal["config", "measured"] = "config"
    theta_init_metric: Literal["adaptation", "relative"] = "adaptation"
    anti_windup: bool = False
    anti_windup_on: Literal["all", "input", "adaptation", "valve_alpha2"] = "all"
    beta3_bound: Literal["none", "bounds", "closed", "rate", "rate_closed"] = "none"
    past_barrier: Literal["floor", "feedback"] = "floor"
    past_barrier_z1: Literal["floor", "feedback"] = "floor"
    beta3_transient: Annotated[float, Field(gt=0.0, le=1e3)] | None = None
    beta3_transient_on: Literal["start", "start_saturation"] = "start"
    residual_tau: Annotated[float, Field(gt=0.0, le=1e3)] | None = None
    beta3_rate: Annotated[float, Field(gt=0.0, le=1e6)] | None = None
    beta3_margin: Annotated[float, Field(ge=0.0, lt=0.5)] = 0.0
    k_theta: tuple[Big, Big, Big, Big] = (1e3, 3e9, 200.0, 1e6)
    theta0: Theta = (2000.0, 2.3e8, 5.2e-3, 1.5e5)
    theta_min: Theta = (1500.0, 2e8, 5e-3, 1e5)
    theta_max: Theta = (3000.0, 3e8, 6e-3, 2e5)
    sigma: tuple[NonNeg, NonNeg, NonNeg, NonNeg, NonNeg] = (1e-3, 1e-2, 1e-2, 5e-3, 1e9)
    sigma_eps: tuple[Pos, Pos, Pos] = (1e-3, 1e-2, 1e-3)
    tau: tuple[Pos, Pos, Pos] = (1e-3, 1e-3, 1e-3)
    dsc_discretization: Literal["foh", "zoh"] = "foh"
    s_sign_printed: bool = False

    def __post_init__(self) -> None:
        for i in range(4):
            lo, hi, t0 = self.theta_min[i], self.theta_max[i], self.theta0[i]
            if not (0.0 < lo <= t0 <= hi):
                raise ValueError(
                    f"theta0[{i}]={t0} must lie in [theta_min[{i}], theta_max[{i}]] = [{lo}, {hi}], lo > 0"
                )


# ---- the compiled law ----------------------------------------------------------------------------
# Constants P (after the N_SF model constants of agents.kernels)
(C_K1, C_K2, C_K3, C_K4, C_W1, C_W3, C_C34, C_KD, C_KC1, C_N1, C_NORM, C_FLOOR, C_PAPER_Z3, C_SIG,
 C_S1, C_S2, C_S3, C_S4, C_S5, C_EPS1, C_EPS2, C_EPS3, C_TAU2, C_ADAPT, C_KT0, C_KT1, C_KT2, C_KT3,
 C_UMAX, C_SSGN, C_AW, C_AW_ALL, C_AW_DO, C_AW_A2, C_B3, C_PAST_FB, C_D3_DECAY, C_B3_ALWAYS, C_B3_CAP,
 C_B3_CLOSED, C_G3R, C_B3LO, C_B3HI, C_KA1, C_KB1, C_LO, C_HI, C_A2LO, C_A2HI, C_KMIN, C_TH_MEAS,
 C_METRIC_AD, C_RES_TAU, C_TMIN0, C_TMIN1, C_TMIN2, C_TMIN3, C_TMAX0, C_TMAX1, C_TMAX2, C_TMAX3, C_DT,
 C_L, C_AT_REST, C_E0, C_E1, C_E2, C_B00, C_B01, C_B02, C_B10, C_B11, C_B12, C_TAU0, C_TAU1,
 C_TAU_S3, C_PAST_FB1, C_B3_RESAT, C_B3_WIN) = range(N_SF, N_SF + 79)
N_P = N_SF + 79
# State S
(S_FIRST, S_SAT, S_D3, S_UCMD_SET, S_UCMD, S_XI_SET, S_XI, S_DHAT, S_TH0, S_TH1, S_TH2, S_TH3,
 S_A_SET0, S_A_SET1, S_A_SET2, S_ALPHA0, S_ALPHA1, S_ALPHA2, S_BPREV0, S_BPREV1, S_BPREV2,
 S_SINCE) = range(22)
N_S = 22


@njit
def _init_theta(p, s, x1, x2, x3, x4, x5):  # noqa: ANN001, ANN201
    """``theta_init: measured``: zero model load-pressure rate at the first measurement."""
    a31, a32, a3 = pressure_terms(p, x1, x2, x3, x4, x5)
    th = np.empty(3)
    th[0], th[1], th[2] = s[S_TH1], s[S_TH2], s[S_TH3]
    if p[C_METRIC_AD] != 0.0:
        g0, g1, g2 = 1.0 / p[C_KT1], 1.0 / p[C_KT2], 1.0 / p[C_KT3]
    else:
        g0, g1, g2 = th[0] * th[0], th[1] * th[1], th[2] * th[2]
    lo = np.empty(3)
    hi = np.empty(3)
    lo[0], lo[1], lo[2] = p[C_TMIN1], p[C_TMIN2], p[C_TMIN3]
    hi[0], hi[1], hi[2] = p[C_TMAX1], p[C_TMAX2], p[C_TMAX3]
    consistent_theta3(th, a31, a32, a3 * x5, g0, g1, g2, lo, hi)
    s[S_TH1], s[S_TH2], s[S_TH3] = th[0], th[1], th[2]
    if p[C_RES_TAU] != 0.0:
        s[S_D3] = -(th[0] * a31 + th[1] * a32 + th[2] * a3 * x5)


@njit
def _blf_law(m, p, s, sg):  # noqa: ANN001, ANN201
    """One step of one actuator (the module docstring's law): measurements ``m`` (SI), state ``s``."""
    LS, PS, v, g2 = p[SF_LS], p[SF_PS], p[SF_V], p[SF_G2]
    Km, inv_m, inv_Tsv, g4 = p[SF_KM], p[SF_INV_M], p[SF_INV_TSV], p[SF_G4]
    k1, k2, k3, k4 = p[C_K1], p[C_K2], p[C_K3], p[C_K4]
    W1, W3, c34, K_d, kc1, n1 = p[C_W1], p[C_W3], p[C_C34], p[C_KD], p[C_KC1], p[C_N1]
    normalize, floor = p[C_NORM] != 0.0, p[C_FLOOR]
    s1, s2, s3, s4, s5 = p[C_S1], p[C_S2], p[C_S3], p[C_S4], p[C_S5]
    u_max, ssgn = p[C_UMAX], p[C_SSGN]
    aw = p[C_AW] != 0.0
    x1, x2 = m[Y] * LS, m[YDOT] * LS
    x3, x4, x5 = m[P_A] * PS, m[P_B] * PS, m[X_V] * LS
    yd, yd1 = m[Y_D] * LS, m[YD1] * LS
    x3bar = x3 - v * x4
    if s[S_FIRST] != 0.0:
        s[S_FIRST] = 0.0
        if p[C_TH_MEAS] != 0.0:
            _init_theta(p, s, x1, x2, x3, x4, x5)
    th1, th2, th3, th4 = s[S_TH0], s[S_TH1], s[S_TH2], s[S_TH3]
    f21, f22 = -Km * x1, -inv_m * x2  # eq. (7)

    if aw and s[S_UCMD_SET] != 0.0 and abs(m[U_PREV] * u_max - s[S_UCMD]) > 0.01 * u_max:
        s[S_SAT] = 1.0  # the applied input was not the command
    sat_prev = s[S_SAT] != 0.0
    d_hat = observer_update(s, S_XI_SET, S_XI, S_DHAT, p[C_L], p[C_DT], p[C_AT_REST] != 0.0, x2,
                            f21 + th1 * f22 + g2 * x3bar, sat_prev and p[C_AW_DO] != 0.0)  # (8)-(9)
    held = sat_prev

    # step 1: position error and the symmetric BLF, eqs. (11), (17)
    z1 = x1 - yd
    phi1 = blf_sym(z1, kc1, floor) / n1
    # past the barrier (phi1 on its floor) the k1 feedback keeps its full weight (past_barrier_z1)
    fb1 = ((1.0 if normalize else kc1 * kc1) if (p[C_PAST_FB1] != 0.0 and z1 * z1 >= kc1 * kc1) else phi1)
    beta1 = -k1 * fb1 * z1 + yd1
    if s1 != 0.0:
        beta1 -= 0.5 * s1 * phi1 * reg_inv(z1, p[C_EPS1])
    alpha1, S1, a1dot = surface_update(s, S_A_SET0, S_ALPHA0, S_BPREV0, p[C_E0], p[C_B00], p[C_B10],
                                       p[C_TAU0], beta1)  # eq. (14)
    a1dot *= ssgn

    # step 2: velocity error, eq. (17) beta_2
    z2 = x2 - alpha1
    r2 = k2 * z2 + W1 * z1 / phi1 + f21 + th1 * f22 + d_hat - a1dot
    if p[C_SIG] != 0.0:
        r2 -= 0.5 * (s2 + s3 + K_d * abs(f22) * s4) * reg_inv(z2, p[C_EPS2])
    beta2 = -r2 / g2
    lo2, hi2 = p[C_A2LO], p[C_A2HI]
    clipped = beta2 < lo2 or beta2 > hi2
    beta2 = lo2 if beta2 < lo2 else (hi2 if beta2 > hi2 else beta2)  # Remark 6
    surface_update(s, S_A_SET1, S_ALPHA1, S_BPREV1, p[C_E1], p[C_B01], p[C_B11], p[C_TAU1], beta2)
    s[S_ALPHA1] = pmin(pmax(s[S_ALPHA1], lo2), hi2)
    alpha2 = s[S_ALPHA1]
    S2 = alpha2 - beta2
    a2dot = -ssgn * S2 / p[C_TAU2]

    # step 3: load-pressure error and the asymmetric BLF, eq. (12)
    z3 = x3bar - alpha2
    lo, hi = p[C_LO], p[C_HI]
    if p[C_PAPER_Z3] != 0.0:
        k_a, k_b = p[C_KA1], p[C_KB1]
    else:
        k_a, k_b = alpha2 - lo, hi - alpha2
        if p[C_KMIN] != 0.0:
            k_a, k_b = pmax(k_a, p[C_KMIN]), pmax(k_b, p[C_KMIN])
    d3, kk = blf_asym(z3, k_a, k_b, floor)
    phi3 = d3 / kk if normalize else d3
    mu3 = 1.0 / phi3
    a31, a32, a3 = pressure_terms(p, x1, x2, x3, x4, x5)
    # past the barrier (phi3 on its floor) the k3 feedback keeps its full weight (past_barrier)
    fb3 = (1.0 if normalize else kk) if (p[C_PAST_FB] != 0.0 and z3 * z3 >= kk) else phi3
    r3 = phi3 * g2 * z2 / W3 + th2 * a31 + th3 * a32 - a2dot + k3 * fb3 * z3 + s[S_D3]
    s[S_D3] *= p[C_D3_DECAY]
    if s5 != 0.0:
        r3 -= 0.5 * phi3 * s5 * reg_inv(z3, p[C_EPS3])
    den3 = th4 * a3
    beta3 = -r3 / den3
    clip3 = False
    g3r, b3lo, b3hi = p[C_G3R], p[C_B3LO], p[C_B3HI]
    # beta3_transient: the bound acts only for that many periods after the start or a saturation
    b3_on = p[C_B3_WIN] < 0.0 or s[S_SINCE] < p[C_B3_WIN]
    if b3_on and p[C_B3_ALWAYS] != 0.0:
        # the model's x3bar rate kept in [gamma (lo - x3bar), gamma (hi - x3bar)] (beta3_bound: rate)
        ff = th2 * a31 + th3 * a32
        b_hi = (g3r * (b3hi - x3bar) - ff) / den3
        b_lo = (g3r * (b3lo - x3bar) - ff) / den3
        if p[C_B3_CAP] != 0.0 and x3bar >= b3hi and b_hi > 0.0:
            b_hi = 0.0
        if p[C_B3_CAP] != 0.0 and x3bar <= b3lo and b_lo < 0.0:
            b_lo = 0.0
        if beta3 > b_hi:
            beta3, clip3 = b_hi, True
        elif beta3 < b_lo:
            beta3, clip3 = b_lo, True
    elif b3_on and p[C_B3] != 0.0 and not (b3lo < x3bar < b3hi):
        # past a bound: the spool may not drive x3bar further out (model rate <= gamma (hi - x3bar))
        ff = th2 * a31 + th3 * a32  # model load-pressure rate with the spool closed
        if x3bar >= b3hi:
            b_hi = (g3r * (b3hi - x3bar) - ff) / den3
            if p[C_B3_CLOSED] != 0.0 and b_hi > 0.0:
                b_hi = 0.0
            if beta3 > b_hi:
                beta3, clip3 = b_hi, True
        else:
            b_lo = (g3r * (b3lo - x3bar) - ff) / den3
            if p[C_B3_CLOSED] != 0.0 and b_lo < 0.0:
                b_lo = 0.0
            if beta3 < b_lo:
                beta3, clip3 = b_lo, True
    alpha3, S3, a3dot = surface_update(s, S_A_SET2, S_ALPHA2, S_BPREV2, p[C_E2], p[C_B02], p[C_B12],
                                       p[C_TAU_S3], beta3)
    a3dot *= ssgn

    # step 4: spool error and the control law, eq. (17)
    z4 = x5 - alpha3
    f4 = -inv_Tsv * x5
    u = -(k4 * z4 + c34 * mu3 * th4 * a3 * z3 + f4 - a3dot) / g4
    sat = u <= -u_max or u >= u_max
    u = -u_max if u < -u_max else (u_max if u > u_max else u)
    if aw:
        # anti-windup: saturated valve, clipped beta_2 or x3bar outside its bounds
        now = (sat or (p[C_AW_ALL] != 0.0 and (clipped or clip3 or not (lo < x3bar < hi)))
               or (p[C_AW_A2] != 0.0 and clipped))
        s[S_SAT] = 1.0 if now else 0.0
        s[S_UCMD] = u
        s[S_UCMD_SET] = 1.0
        frozen = held or now
    else:
        frozen = False
    s[S_SINCE] = 0.0 if (p[C_B3_RESAT] != 0.0 and (sat or frozen)) else s[S_SINCE] + 1.0

    # adaptive laws (15) with the projection (16), advanced for the next period
    if p[C_ADAPT] != 0.0 and not frozen:
        w = W3 * mu3 * z3
        dt = p[C_DT]
        s[S_TH0] = projected_update(s[S_TH0], z2 * f22 / p[C_KT0], p[C_TMIN0], p[C_TMAX0], dt)
        s[S_TH1] = projected_update(s[S_TH1], w * a31 / p[C_KT1], p[C_TMIN1], p[C_TMAX1], dt)
        s[S_TH2] = projected_update(s[S_TH2], w * a32 / p[C_KT2], p[C_TMIN2], p[C_TMAX2], dt)
        s[S_TH3] = projected_update(s[S_TH3], w * a3 * x5 / p[C_KT3], p[C_TMIN3], p[C_TMAX3], dt)

    vals = (z1, z2, z3, z4, beta1, beta2, beta3, alpha1, alpha2, alpha3, S1, S2, S3, d_hat,
            th1, th2, th3, th4, k_a, k_b, u)
    for q in range(21):
        sg[q] = vals[q]
    return u


@njit
def blf_dsc_kernel(obs, envs, starts, P, S, S0, out, sig):  # noqa: ANN001, ANN201 - kernel signature
    """The BLF-DSC law over a batch (signature in :mod:`agents.kernels`)."""
    m = np.empty(NF)
    for r in range(envs.shape[0]):
        i = begin_row(envs, starts, S, S0, r)
        for j in range(P.shape[1]):
            u = _blf_law(measurements(obs, r, j, m), P[i, j], S[i, j], sig[r, j])
            out[r, j] = normalized(u, P[i, j, C_UMAX])


class BLFDSCController(ActuatorController):
    """BLF-DSC controller of one actuator (see the module docstring)."""

    signals = (
        "z1", "z2", "z3", "z4", "beta1", "beta2", "beta3", "alpha1", "alpha2", "alpha3",
        "S1", "S2", "S3", "d_hat", "theta_hat1", "theta_hat2", "theta_hat3", "theta_hat4",
        "k_a", "k_b", "u",
    )
    kernel = blf_dsc_kernel

    def _units(self) -> dict[str, float]:
        """Factors from controller units to SI of each logged signal."""
        L, P = 1.0 / LENGTH_UNITS[self.config.length_unit], 1.0 / PRESSURE_UNITS[self.config.pressure_unit]
        return {"z1": L, "z2": L, "z3": P, "z4": L, "beta1": L, "beta2": P, "beta3": L,
                "alpha1": L, "alpha2": P, "alpha3": L, "S1": L, "S2": P, "S3": L, "d_hat": L,
                "k_a": P, "k_b": P}

    def constants(self) -> NDArray[np.float64]:
        """The model constants and the law's (layout ``C_*`` of this module)."""
        c: BLFDSCConfig = self.config
        params, dt = self.params, self.dt
        p = np.zeros(N_P)
        p[:N_SF] = strict_feedback_constants(model_params(params, c.m_model), c.length_unit, c.pressure_unit,
                                             c.tanh_k, c.f32_printed, c.sqrt_floor)
        LS, PS = p[SF_LS], p[SF_PS]
        kc = c.k_c1 if c.k_c1 is not None else (self.k_c1_env if self.k_c1_env is not None else 1e-3)
        kc1 = kc * LS
        v, ps, pr = params.v, params.p_s, params.p_r
        lo, hi = self.x3bar_bounds[0] * PS, self.x3bar_bounds[1] * PS
        mg = c.alpha2_margin * (hi - lo)
        if c.alpha2_bound == "paper":
            a2_lo, a2_hi = pr * PS, ps * PS  # Remark 6 as printed
        elif c.alpha2_bound == "bounds":
            a2_lo, a2_hi = lo + mg, hi - mg
        else:
            a2_lo, a2_hi = -math.inf, math.inf
        s1, s2, s3, s4, s5 = c.sigma
        mb = c.beta3_margin * (hi - lo)
        vals = {
            C_K1: c.k1, C_K2: c.k2, C_K3: c.k3, C_K4: c.k4, C_W1: c.W1, C_W3: c.W3, C_C34: c.W3 / c.W4,
            C_KD: c.K_d, C_KC1: kc1, C_N1: kc1 * kc1 if c.normalize_barriers else 1.0,
            C_NORM: c.normalize_barriers, C_FLOOR: c.barrier_floor, C_PAPER_Z3: c.barrier_z3 == "paper",
            C_SIG: bool(s2 or s3 or s4), C_S1: s1, C_S2: s2, C_S3: s3, C_S4: s4, C_S5: s5,
            C_EPS1: c.sigma_eps[0], C_EPS2: c.sigma_eps[1], C_EPS3: c.sigma_eps[2], C_TAU2: c.tau[1],
            C_ADAPT: c.adapt, C_KT0: c.k_theta[0], C_KT1: c.k_theta[1], C_KT2: c.k_theta[2],
            C_KT3: c.k_theta[3], C_UMAX: params.u_max, C_SSGN: -1.0 if c.s_sign_printed else 1.0,
            C_AW: c.anti_windup, C_AW_ALL: c.anti_windup_on == "all",
            C_AW_DO: c.anti_windup_on != "adaptation",
            C_AW_A2: c.anti_windup_on == "valve_alpha2", C_B3: c.beta3_bound != "none",
            C_PAST_FB: c.past_barrier == "feedback",
            C_D3_DECAY: 0.0 if c.residual_tau is None else math.exp(-dt / c.residual_tau),
            C_B3_ALWAYS: c.beta3_bound in ("rate", "rate_closed"), C_B3_CAP: c.beta3_bound == "rate_closed",
            C_B3_CLOSED: c.beta3_bound == "closed", C_G3R: c.k3 if c.beta3_rate is None else c.beta3_rate,
            C_B3LO: lo + mb, C_B3HI: hi - mb,
            C_KA1: ((v + 1.0) * ps - pr) * PS, C_KB1: (ps - (v + 1.0) * pr) * PS,  # eq. (12)
            C_LO: lo, C_HI: hi, C_A2LO: a2_lo, C_A2HI: a2_hi,
            # without Remark 6's bound inside (lo, hi) the moving barriers are kept >= 1 % of the range
            C_KMIN: 0.0 if c.alpha2_bound == "bounds" else 0.01 * (hi - lo),
            C_TH_MEAS: c.theta_init == "measured", C_METRIC_AD: c.theta_init_metric == "adaptation",
            C_RES_TAU: c.residual_tau is not None, C_DT: dt,
            C_L: (1.0 - math.exp(-c.K_d * dt)) / dt if c.K_d > 0.0 else 0.0, C_AT_REST: c.do_init == "rest",
            C_PAST_FB1: c.past_barrier_z1 == "feedback",
            C_B3_RESAT: c.beta3_transient_on == "start_saturation",
            C_B3_WIN: -1.0 if c.beta3_transient is None else int(round(c.beta3_transient / dt)),
        }
        for i in range(4):
            vals[C_TMIN0 + i] = c.theta_min[i]
            vals[C_TMAX0 + i] = c.theta_max[i]
        tau_idx = (C_TAU0, C_TAU1, C_TAU_S3)
        for i in range(3):
            tau = c.tau[i]
            e = math.exp(-dt / tau)
            if c.dsc_discretization == "zoh":
                b0, b1 = 0.0, 1.0 - e
            else:
                rr = tau / dt * (1.0 - e)
                b0, b1 = 1.0 - rr, rr - e
            vals[C_E0 + i], vals[C_B00 + i], vals[C_B10 + i], vals[tau_idx[i]] = e, b0, b1, tau
        for k, val in vals.items():
            p[k] = float(val)
        return p

    def initial_state(self) -> NDArray[np.float64]:
        """First-step flag set, observer and surfaces unset, ``theta_hat = theta0``."""
        s = np.zeros(N_S)
        s[S_FIRST] = 1.0
        s[S_TH0:S_TH3 + 1] = self.config.theta0
        return s


def _declare(name: str, config_file: str, doc: str, **kw: Any) -> Law:
    return declare(name, BLFDSCController, BLFDSCConfig, config_file, doc, knobs=BacksteppingKnobs(name),
                   **kw)


# the named controllers of this law (entry points of ``ehagym.controllers`` in pyproject.toml)
blf_dsc = _declare("blf_dsc", "blf_dsc_tuned.yaml", "the proposed BLF-DSC controller, eqs. (8)-(17), tuned",
                   box="blf_dsc.yaml", reproduce=Reproduction("Proposed", study="blf_dsc"))
blf_dsc_plain = _declare("blf_dsc_plain", "blf_dsc_plain.yaml",
                         "BLF-DSC without start-up and saturation handling (ablation)")
blf_dsc_paper = _declare("blf_dsc_paper", "blf_dsc_paper.yaml", "BLF-DSC with the printed values",
                         reproduce=Reproduction("Proposed"))
blf_dsc_bench = _declare("blf_dsc_bench", "blf_dsc_bench.yaml",
                         "BLF-DSC for the 8-bit encoder (widened k_c1)",
                         reproduce=Reproduction("Proposed", settings=("encoder8bit",)))
