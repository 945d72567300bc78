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
from typing import Annotated, Literal

from pydantic import Field
from pydantic.dataclasses import dataclass

from agents.base import CONFIG_CFG, P_A, P_B, U_PREV, X_V, Y_D, YD1, YDOT, ActuatorController, Meas, Y
from agents.blocks import (
    BacksteppingConfig,
    DisturbanceObserver,
    DynamicSurface,
    Pos,
    ProjectedEstimator,
    StrictFeedback,
    blf_asym,
    blf_sym,
    consistent_theta,
    model_params,
    reg_inv,
)

__all__ = ["BLFDSCConfig", "BLFDSCController"]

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
        :func:`agents.blocks.consistent_theta`.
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
        ``"foh"`` or ``"zoh"`` (see :class:`agents.blocks.DynamicSurface`).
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


class BLFDSCController(ActuatorController):
    """BLF-DSC controller of one actuator (see the module docstring)."""

    signals = (
        "z1", "z2", "z3", "z4", "beta1", "beta2", "beta3", "alpha1", "alpha2", "alpha3",
        "S1", "S2", "S3", "d_hat", "theta_hat1", "theta_hat2", "theta_hat3", "theta_hat4",
        "k_a", "k_b", "u",
    )

    def _units(self) -> dict[str, float]:
        """Factors from controller units to SI of each logged signal."""
        L, P = 1.0 / self.sf.LS, 1.0 / self.sf.PS
        return {"z1": L, "z2": L, "z3": P, "z4": L, "beta1": L, "beta2": P, "beta3": L,
                "alpha1": L, "alpha2": P, "alpha3": L, "S1": L, "S2": P, "S3": L, "d_hat": L,
                "k_a": P, "k_b": P}

    def __init__(self, params, dt, config, k_c1=None, x3bar_bounds=None, log_signals=True) -> None:  # noqa: D107
        c: BLFDSCConfig = config
        self.sf = StrictFeedback(model_params(params, c.m_model), c.length_unit, c.pressure_unit,
                                 c.tanh_k, c.f32_printed, c.sqrt_floor)
        self.do = DisturbanceObserver(c.K_d, dt, c.do_init == "rest")
        self.est = [ProjectedEstimator(c.theta0[i], c.theta_min[i], c.theta_max[i], dt) for i in range(4)]
        self.dsc = [DynamicSurface(c.tau[i], dt, c.dsc_discretization) for i in range(3)]
        super().__init__(params, dt, config, k_c1, x3bar_bounds, log_signals)
        sf, PS = self.sf, self.sf.PS
        kc = c.k_c1 if c.k_c1 is not None else (self.k_c1_env if self.k_c1_env is not None else 1e-3)
        self.kc1 = kc * sf.LS
        v, ps, pr = params.v, params.p_s, params.p_r
        self.ka1 = ((v + 1.0) * ps - pr) * PS  # eq. (12)
        self.kb1 = (ps - (v + 1.0) * pr) * PS
        self.lo, self.hi = self.x3bar_bounds[0] * PS, self.x3bar_bounds[1] * PS
        m = c.alpha2_margin * (self.hi - self.lo)
        if c.alpha2_bound == "paper":
            self.a2_lo, self.a2_hi = pr * PS, ps * PS  # Remark 6 as printed
        elif c.alpha2_bound == "bounds":
            self.a2_lo, self.a2_hi = self.lo + m, self.hi - m
        else:
            self.a2_lo, self.a2_hi = -float("inf"), float("inf")
        # without Remark 6's bound inside (lo, hi) the moving barriers are kept >= 1 % of the range
        self._kmin = 0.0 if c.alpha2_bound == "bounds" else 0.01 * (self.hi - self.lo)
        s1, s2, s3, s4, s5 = c.sigma
        # constants of compute(), unpacked once per step
        self._p = (sf.LS, PS, sf.v, sf.g2, sf.Km, sf.inv_m, sf.inv_Tsv, sf.g4, c.k1, c.k2, c.k3, c.k4,
                   c.W1, c.W3, c.W3 / c.W4, c.K_d, self.kc1,
                   self.kc1 * self.kc1 if c.normalize_barriers else 1.0, c.normalize_barriers,
                   c.barrier_floor, c.barrier_z3 == "paper", bool(s2 or s3 or s4), s1, s2, s3, s4, s5,
                   *c.sigma_eps, c.tau[1], c.adapt, tuple(c.k_theta), params.u_max,
                   -1.0 if c.s_sign_printed else 1.0)
        self._aw = c.anti_windup
        self._aw_all = c.anti_windup_on == "all"
        self._aw_do = c.anti_windup_on != "adaptation"
        self._aw_a2 = c.anti_windup_on == "valve_alpha2"
        self._b3 = c.beta3_bound != "none"
        self._past_fb = c.past_barrier == "feedback"
        self._past_fb1 = c.past_barrier_z1 == "feedback"
        self._d3_decay = 0.0 if c.residual_tau is None else math.exp(-dt / c.residual_tau)
        self._b3_always = c.beta3_bound in ("rate", "rate_closed")
        self._b3_cap = c.beta3_bound == "rate_closed"
        self._b3_closed = c.beta3_bound == "closed"
        self._g3r = c.k3 if c.beta3_rate is None else c.beta3_rate
        mb = c.beta3_margin * (self.hi - self.lo)
        self._b3lo, self._b3hi = self.lo + mb, self.hi - mb
        # beta3_transient: the bound acts only for that many periods after the start or a saturation
        self._b3_resat = c.beta3_transient_on == "start_saturation"
        self._b3_win = None if c.beta3_transient is None else int(round(c.beta3_transient / dt))

    def _init_theta(self, x1: float, x2: float, x3: float, x4: float, x5: float) -> None:
        """``theta_init: measured``: zero model load-pressure rate at the first measurement."""
        f31, f32, g3 = self.sf.pressure_terms(x1, x2, x3, x4, x5)
        c, est = self.config, self.est[1:]
        if c.theta_init_metric == "adaptation":
            gamma = tuple(1.0 / k for k in c.k_theta[1:])
        else:
            gamma = tuple(e.theta * e.theta for e in est)
        th = consistent_theta([e.theta for e in est], (f31, f32, g3 * x5), gamma,
                              tuple(c.theta_min[1:]), tuple(c.theta_max[1:]))
        for e, t in zip(est, th, strict=True):
            e.theta = t
        if c.residual_tau is not None:
            # what the bounded estimates cannot absorb: the model's rate error at the first sample
            self._d3 = -(th[0] * f31 + th[1] * f32 + th[2] * g3 * x5)

    def reset(self) -> None:
        """Reset observer, estimates, dynamic surfaces and log."""
        super().reset()
        self._first = True
        self._sat = False
        self._d3 = 0.0
        self._u_cmd: float | None = None
        self._since = 0  # periods since the start or the last saturated period
        self.do.reset()
        for e in self.est:
            e.reset()
        for f in self.dsc:
            f.reset()

    def compute(self, m: Meas) -> float:
        """Valve voltage [V] for the measurements ``m`` (SI)."""
        (LS, PS, v, g2, Km, inv_m, inv_Tsv, g4, k1, k2, k3, k4, W1, W3, c34, K_d, kc1, n1, normalize,
         floor, paper_z3, sig, s1, s2, s3, s4, s5, eps1, eps2, eps3, tau2, adapt, kt, u_max, ssgn) = self._p
        x1, x2 = m[Y] * LS, m[YDOT] * LS
        x3, x4, x5 = m[P_A] * PS, m[P_B] * PS, m[X_V] * LS
        yd, yd1 = m[Y_D] * LS, m[YD1] * LS
        x3bar = x3 - v * x4
        est = self.est
        if self._first:
            self._first = False
            if self.config.theta_init == "measured":
                self._init_theta(x1, x2, x3, x4, x5)
        th1, th2, th3, th4 = est[0].theta, est[1].theta, est[2].theta, est[3].theta
        f21, f22 = -Km * x1, -inv_m * x2  # eq. (7)

        if self._aw and self._u_cmd is not None and abs(m[U_PREV] * u_max - self._u_cmd) > 0.01 * u_max:
            self._sat = True  # the applied input was not the command
        d_hat = self.do.update(x2, f21 + th1 * f22 + g2 * x3bar, self._sat and self._aw_do)  # (8)-(9)
        held = self._sat

        # step 1: position error and the symmetric BLF, eqs. (11), (17)
        z1 = x1 - yd
        phi1 = blf_sym(z1, kc1, floor) / n1
        # past the barrier (phi1 on its floor) the k1 feedback keeps its full weight (past_barrier_z1)
        fb1 = ((1.0 if normalize else kc1 * kc1) if (self._past_fb1 and z1 * z1 >= kc1 * kc1) else phi1)
        beta1 = -k1 * fb1 * z1 + yd1
        if s1:
            beta1 -= 0.5 * s1 * phi1 * reg_inv(z1, eps1)
        alpha1, S1, a1dot = self.dsc[0].update(beta1)  # eq. (14)
        a1dot *= ssgn

        # step 2: velocity error, eq. (17) beta_2
        z2 = x2 - alpha1
        r2 = k2 * z2 + W1 * z1 / phi1 + f21 + th1 * f22 + d_hat - a1dot
        if sig:
            r2 -= 0.5 * (s2 + s3 + K_d * abs(f22) * s4) * reg_inv(z2, eps2)
        beta2 = -r2 / g2
        lo2, hi2 = self.a2_lo, self.a2_hi
        clipped = beta2 < lo2 or beta2 > hi2
        beta2 = lo2 if beta2 < lo2 else (hi2 if beta2 > hi2 else beta2)  # Remark 6
        self.dsc[1].update(beta2)
        alpha2 = self.dsc[1].clamp(lo2, hi2)
        S2 = alpha2 - beta2
        a2dot = -ssgn * S2 / tau2

        # step 3: load-pressure error and the asymmetric BLF, eq. (12)
        z3 = x3bar - alpha2
        if paper_z3:
            k_a, k_b = self.ka1, self.kb1
        else:
            k_a, k_b = alpha2 - self.lo, self.hi - alpha2
            if self._kmin:
                k_a, k_b = max(k_a, self._kmin), max(k_b, self._kmin)
        d3, kk = blf_asym(z3, k_a, k_b, floor)
        phi3 = d3 / kk if normalize else d3
        mu3 = 1.0 / phi3
        f31, f32, g3 = self.sf.pressure_terms(x1, x2, x3, x4, x5)
        # past the barrier (phi3 on its floor) the k3 feedback keeps its full weight (past_barrier)
        fb3 = (1.0 if normalize else kk) if (self._past_fb and z3 * z3 >= kk) else phi3
        r3 = phi3 * g2 * z2 / W3 + th2 * f31 + th3 * f32 - a2dot + k3 * fb3 * z3 + self._d3
        self._d3 *= self._d3_decay
        if s5:
            r3 -= 0.5 * phi3 * s5 * reg_inv(z3, eps3)
        den3 = th4 * g3
        beta3 = -r3 / den3
        clip3 = False
        b3_on = self._b3_win is None or self._since < self._b3_win
        if b3_on and self._b3_always:
            # the model's x3bar rate kept in [gamma (lo - x3bar), gamma (hi - x3bar)] (beta3_bound: rate)
            ff = th2 * f31 + th3 * f32
            b_hi = (self._g3r * (self._b3hi - x3bar) - ff) / den3
            b_lo = (self._g3r * (self._b3lo - x3bar) - ff) / den3
            if self._b3_cap and x3bar >= self._b3hi and b_hi > 0.0:
                b_hi = 0.0
            if self._b3_cap and x3bar <= self._b3lo and b_lo < 0.0:
                b_lo = 0.0
            if beta3 > b_hi:
                beta3, clip3 = b_hi, True
            elif beta3 < b_lo:
                beta3, clip3 = b_lo, True
        elif b3_on and self._b3 and not (self._b3lo < x3bar < self._b3hi):
            # past a bound: the spool may not drive x3bar further out (model rate <= gamma (hi - x3bar))
            ff = th2 * f31 + th3 * f32  # model load-pressure rate with the spool closed
            if x3bar >= self._b3hi:
                b_hi = (self._g3r * (self._b3hi - x3bar) - ff) / den3
                if self._b3_closed and b_hi > 0.0:
                    b_hi = 0.0
                if beta3 > b_hi:
                    beta3, clip3 = b_hi, True
            else:
                b_lo = (self._g3r * (self._b3lo - x3bar) - ff) / den3
                if self._b3_closed and b_lo < 0.0:
                    b_lo = 0.0
                if beta3 < b_lo:
                    beta3, clip3 = b_lo, True
        alpha3, S3, a3dot = self.dsc[2].update(beta3)
        a3dot *= ssgn

        # step 4: spool error and the control law, eq. (17)
        z4 = x5 - alpha3
        f4 = -inv_Tsv * x5
        u = -(k4 * z4 + c34 * mu3 * th4 * g3 * z3 + f4 - a3dot) / g4
        sat = u <= -u_max or u >= u_max
        u = -u_max if u < -u_max else (u_max if u > u_max else u)
        if self._aw:
            # anti-windup: saturated valve, clipped beta_2 or x3bar outside its bounds
            self._sat = sat or (self._aw_all and (clipped or clip3 or not (self.lo < x3bar < self.hi))) \
                or (self._aw_a2 and clipped)
            self._u_cmd = u
            frozen = held or self._sat
        else:
            frozen = False
        self._since = 0 if (self._b3_resat and (sat or frozen)) else self._since + 1

        # adaptive laws (15) with the projection (16), advanced for the next period
        if adapt and not frozen:
            w = W3 * mu3 * z3
            est[0].update(z2 * f22 / kt[0])
            est[1].update(w * f31 / kt[1])
            est[2].update(w * f32 / kt[2])
            est[3].update(w * g3 * x5 / kt[3])

        if self.log_signals:
            self._rows.append((z1, z2, z3, z4, beta1, beta2, beta3, alpha1, alpha2, alpha3, S1, S2, S3,
                               d_hat, th1, th2, th3, th4, k_a, k_b, u))
        return u
