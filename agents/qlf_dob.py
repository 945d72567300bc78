"""Baseline QLF-DOB: backstepping with a quadratic Lyapunov function and the observer, eq. (23).

Nominal parameters ``theta_bar`` (no adaptation, no state constraint). The virtual-control
derivatives are computed analytically by the chain rule, not by finite differences:

* the model rates of eq. (7) (nominal ``theta_bar``, the smoothed sign of Remark 3) give
  ``x1dot = x2``, ``x2dot = f21 + theta1 f22 + g2 x3bar + d_hat``, ``dx3/dt``, ``dx4/dt``;
* the observer estimate is taken as constant along the model (``d_hat_dot = 0``: under the model
  the observer's innovation is zero);
* the spool rate uses the previous (held) command, ``x5dot = (K_sv u_prev - x5) / T_sv``, since
  the current one is being computed;
* the reference's exact derivatives up to ``y_d''''`` come from the observation.

With Lyapunov weights ``W1, W3, W4`` on the ``z1``, ``z3``, ``z4`` terms of
``V = (W1 z1^2 + z2^2 + W3 z3^2 + W4 z4^2) / 2`` (eq. (23) as printed is ``W = 1``)::

    alpha_1 = -k1 z1 + yd_dot
    alpha_2 = (-k2 z2 - f21 - theta1 f22 - W1 z1 - d_hat + alpha_1_dot) / g2
    alpha_3 = (-k3 z3 - g2 z2 / W3 - theta2 f31 - theta3 f32 + alpha_2_dot) / (theta4 g3)
    u       = (-k4 z4 - (W3 / W4) theta4 g3 z3 - f4 + alpha_3_dot) / g4

Eq. (23) prints ``+ d_hat`` in ``alpha_2``; with ``d = -F_L / m`` that doubles the load instead of
cancelling it (``d_hat_sign: printed`` restores it).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field
from pydantic.dataclasses import dataclass

from agents.base import (
    CONFIG_CFG,
    P_A,
    P_B,
    U_PREV,
    X_V,
    Y_D,
    YD1,
    YD2,
    YD3,
    YD4,
    YDOT,
    ActuatorController,
    Meas,
    Y,
)
from agents.blocks import (
    BacksteppingConfig,
    DisturbanceObserver,
    Pos,
    StrictFeedback,
    consistent_theta,
    model_params,
)

__all__ = ["QLFDOBConfig", "QLFDOBController"]



@dataclass(config=CONFIG_CFG)
class QLFDOBConfig(BacksteppingConfig):
    """Configuration of :class:`QLFDOBController` (see ``configs/controllers/qlf_dob_*.yaml``).

    Attributes
    ----------
    length_unit, pressure_unit : str
        Controller unit system.
    k1, k2, k3, k4 : float
        Control gains of (23).
    W1, W3, W4 : float
        Lyapunov weights (printed: 1).
    K_d : float
        Observer gain [1/s].
    do_init : str
        Observer start, ``"zero"`` or ``"rest"`` (see :class:`agents.blocks.DisturbanceObserver`).
    d_hat_sign : str
        ``"corrected"``: ``-d_hat`` in ``alpha_2`` (cancels the load); ``"printed"``: ``+d_hat``.
    theta : tuple of 4 floats or None
        ``theta_bar``, SI; None takes the nominal actuator parameters'.
    theta_init : str
        ``"config"``: ``theta_bar`` as given. ``"measured"``: ``theta_bar_2..4`` moved once, at
        the first measurement and within ``[theta_min, theta_max]``, so that the model's
        load-pressure rate there is zero (as BLF-DSC's ``theta_init``; metric
        ``diag(theta_bar_i^2)``, i.e. equal relative changes), then held.
    theta_min, theta_max : tuple of 4 floats
        Bounds of that correction, SI (the paper's parameter bounds).
    anti_windup : bool
        Hold the observer's ``d_hat`` in a period after the loop saturated (as BLF-DSC's
        ``anti_windup``; QLF-DOB has no adaptation to freeze).
    anti_windup_on : str
        ``"all"``: a saturated valve command or ``x3bar`` outside the load-pressure bounds;
        ``"input"`` (BLF-DSC's default trigger): the valve command at ``u_max`` or the applied
        input (the observation's ``u_prev``) differing from the last command by more than 1 % of
        ``u_max``.
    tanh_k : float
        Smoothed-sign slope [1/m].
    f32_printed : bool
        ``f32`` with ``(h1 + h2)`` as printed.
    sqrt_floor : float
        Smallest pressure drop under the square roots of ``g3`` [Pa].
    m_model : float or None
        Moving mass ``m`` [kg] of the controller's model; None: the nominal actuator parameters'
        (see :class:`agents.blf_dsc.BLFDSCConfig`).
    """

    K_d: Annotated[float, Field(ge=0.0, le=1e12)] = 100.0
    do_init: Literal["zero", "rest"] = "zero"
    d_hat_sign: Literal["corrected", "printed"] = "corrected"
    theta: tuple[Pos, Pos, Pos, Pos] | None = None
    theta_init: Literal["config", "measured"] = "config"
    theta_min: tuple[Pos, Pos, Pos, Pos] = (1500.0, 2e8, 5e-3, 1e5)
    theta_max: tuple[Pos, Pos, Pos, Pos] = (3000.0, 3e8, 6e-3, 2e5)
    anti_windup: bool = False
    anti_windup_on: Literal["all", "input"] = "all"


class QLFDOBController(ActuatorController):
    """QLF-DOB controller of one actuator (see the module docstring)."""

    signals = ("z1", "z2", "z3", "z4", "alpha1", "alpha2", "alpha3", "alpha1_dot", "alpha2_dot",
               "alpha3_dot", "d_hat", "u")

    def __init__(self, params, dt, config, k_c1=None, x3bar_bounds=None, log_signals=True) -> None:  # noqa: D107
        c: QLFDOBConfig = config
        self.sf = StrictFeedback(model_params(params, c.m_model), c.length_unit, c.pressure_unit,
                                 c.tanh_k, c.f32_printed, c.sqrt_floor)
        self.theta0 = tuple(c.theta) if c.theta is not None else params.theta
        self.theta = self.theta0
        self.do = DisturbanceObserver(c.K_d, dt, c.do_init == "rest")
        self.Ksv = params.K_sv * self.sf.LS
        super().__init__(params, dt, config, k_c1, x3bar_bounds, log_signals)

    def _units(self) -> dict[str, float]:
        L, P = 1.0 / self.sf.LS, 1.0 / self.sf.PS
        return {"z1": L, "z2": L, "z3": P, "z4": L, "alpha1": L, "alpha2": P, "alpha3": L,
                "alpha1_dot": L, "alpha2_dot": P, "alpha3_dot": L, "d_hat": L}

    def reset(self) -> None:
        """Reset the observer, ``theta_bar`` and the log."""
        super().reset()
        self.theta = self.theta0
        self._first = True
        self._sat = False
        self._u_cmd: float | None = None
        self.do.reset()

    def virtual_controls(
        self, x: tuple[float, float, float, float, float], ref: tuple[float, float, float, float, float],
        d_hat: float, u_prev: float,
    ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """Errors ``z1..z4``, virtual controls ``alpha_1..3`` and their analytic time derivatives.

        Parameters
        ----------
        x : tuple
            ``(x1, x2, x3, x4, x5)`` in controller units.
        ref : tuple
            ``(y_d, y_d', y_d'', y_d''', y_d'''')`` in controller units.
        d_hat : float
            Observer estimate [L/s^2].
        u_prev : float
            Previous valve command [V] (for the model spool rate).
        """
        c, sf = self.config, self.sf
        x1, x2, x3, x4, x5 = x
        yd, yd1, yd2, yd3, yd4 = ref
        th1, th2, th3, th4 = self.theta
        g2, Km, im, v = sf.g2, sf.Km, sf.inv_m, sf.v
        x3bar = x3 - v * x4
        f21, f22 = sf.f21(x1), sf.f22(x2)
        # model rates along eq. (7), d_hat held
        a2 = f21 + th1 * f22 + g2 * x3bar + d_hat
        x3d, x4d = sf.chamber_rates(x1, x2, x3, x4, x5, self.theta)
        x3bd = x3d - v * x4d
        x5d = (self.Ksv * u_prev - x5) * sf.inv_Tsv
        a2d = -Km * x2 - th1 * im * a2 + g2 * x3bd
        # step 1
        z1, z1d, z1dd, z1ddd = x1 - yd, x2 - yd1, a2 - yd2, a2d - yd3
        al1 = -c.k1 * z1 + yd1
        al1d, al1dd, al1ddd = -c.k1 * z1d + yd2, -c.k1 * z1dd + yd3, -c.k1 * z1ddd + yd4
        # step 2
        z2, z2d, z2dd = x2 - al1, a2 - al1d, a2d - al1dd
        sgn = -1.0 if c.d_hat_sign == "corrected" else 1.0
        al2 = (-c.k2 * z2 - f21 - th1 * f22 - c.W1 * z1 + sgn * d_hat + al1d) / g2
        al2d = (-c.k2 * z2d + Km * x2 + th1 * im * a2 - c.W1 * z1d + al1dd) / g2
        al2dd = (-c.k2 * z2dd + Km * a2 + th1 * im * a2d - c.W1 * z1dd + al1ddd) / g2
        # step 3
        z3, z3d = x3bar - al2, x3bd - al2d
        f31, f32 = sf.f31(x1, x2), sf.f32(x1, x3, x4)
        g3 = sf.g3(x1, x3, x4, x5)
        n = -c.k3 * z3 - g2 * z2 / c.W3 - th2 * f31 - th3 * f32 + al2d
        nd = (-c.k3 * z3d - g2 * z2d / c.W3 - th2 * sf.df31(x1, x2, x2, a2)
              - th3 * sf.df32(x1, x3, x4, x2, x3d, x4d) + al2dd)
        den = th4 * g3
        dden = th4 * sf.dg3(x1, x3, x4, x5, x2, x3d, x4d, x5d)
        al3 = n / den
        al3d = (nd * den - n * dden) / (den * den)
        z4 = x5 - al3
        return (z1, z2, z3, z4, g3), (al1, al2, al3), (al1d, al2d, al3d)

    def compute(self, m: Meas) -> float:
        """Valve voltage [V] for the measurements ``m`` (SI)."""
        c, sf = self.config, self.sf
        LS, PS = sf.LS, sf.PS
        x = (m[Y] * LS, m[YDOT] * LS, m[P_A] * PS, m[P_B] * PS, m[X_V] * LS)
        ref = (m[Y_D] * LS, m[YD1] * LS, m[YD2] * LS, m[YD3] * LS, m[YD4] * LS)
        u_max = self.params.u_max
        u_prev = m[U_PREV] * u_max
        if self._first:
            self._first = False
            if c.theta_init == "measured":
                th = self.theta
                r = (sf.f31(x[0], x[1]), sf.f32(x[0], x[2], x[3]), sf.g3(x[0], x[2], x[3], x[4]) * x[4])
                new = consistent_theta(list(th[1:]), r, tuple(t * t for t in th[1:]),
                                       tuple(c.theta_min[1:]), tuple(c.theta_max[1:]))
                self.theta = (th[0], *new)
        th1 = self.theta[0]
        x3bar = x[2] - sf.v * x[3]
        if (c.anti_windup and c.anti_windup_on == "input" and self._u_cmd is not None
                and abs(u_prev - self._u_cmd) > 0.01 * u_max):
            self._sat = True  # the applied input was not the command
        d_hat = self.do.update(x[1], sf.f21(x[0]) + th1 * sf.f22(x[1]) + sf.g2 * x3bar, self._sat)  # (8)-(9)
        (z1, z2, z3, z4, g3), al, ald = self.virtual_controls(x, ref, d_hat, u_prev)
        f4 = -sf.inv_Tsv * x[4]
        u = (-c.k4 * z4 - (c.W3 / c.W4) * self.theta[3] * g3 * z3 - f4 + ald[2]) / sf.g4
        if c.anti_windup:
            lo, hi = self.x3bar_bounds[0] * PS, self.x3bar_bounds[1] * PS
            self._sat = u <= -u_max or u >= u_max or (c.anti_windup_on == "all" and not (lo < x3bar < hi))
        u = min(max(u, -u_max), u_max)
        self._u_cmd = u
        if self.log_signals:
            self._rows.append((z1, z2, z3, z4, al[0], al[1], al[2], ald[0], ald[1], ald[2], d_hat, u))
        return u
