"""Building blocks of the analytic controllers in Python floats: the reference of agents.kernels.

* :class:`StrictFeedback`: the functions of the strict-feedback model, eq. (7), from *nominal*
  parameters, in the controller's unit system, with the partial derivatives QLF-DOB's chain
  rule needs.
* :class:`DisturbanceObserver`: eqs. (8)-(9), discretized so that the estimate error of a
  constant disturbance decays exactly as ``exp(-K_d t)`` at the samples.
* :func:`project` / :class:`ProjectedEstimator`: the projection (16) and the adaptive laws (15).
* :class:`DynamicSurface`: the first-order dynamic-surface filter (14), with two stated
  discretizations.
* :func:`blf_sym`, :func:`blf_asym`, :func:`reg_inv`: barrier-Lyapunov helpers with bounded
  treatment of their singular points.

Unit system
-----------
The controllers compute with lengths (position, velocity, spool) in ``length_unit`` and pressures
in ``pressure_unit`` (default mm and MPa); time in s, voltage in V. The uncertain parameters
``theta = (b, beta_e, beta_e C_tl, beta_e C_d w sqrt(2/rho))`` stay in SI (N s/m, Pa, m^3/s,
Pa m^2/(s sqrt(Pa))), the units of the paper's bounds and initial values; the regressors below
carry the unit conversion, so that e.g. ``theta_2 * f31`` is a pressure rate in controller units.
"""

from __future__ import annotations

import math

from agents.blocks import LENGTH_UNITS, PRESSURE_UNITS, BacksteppingConfig, Pos, model_params  # noqa: F401
from ehagym.physics.params import EHAParams

__all__ = [
    "LENGTH_UNITS",
    "PRESSURE_UNITS",
    "DisturbanceObserver",
    "DynamicSurface",
    "ProjectedEstimator",
    "StrictFeedback",
    "blf_asym",
    "blf_sym",
    "consistent_theta",
    "model_params",
    "project",
    "reg_inv",
]



class StrictFeedback:
    """Functions of the strict-feedback model, eq. (7), from nominal parameters.

    States in controller units: ``x1`` position [L], ``x2`` velocity [L/s], ``x3 = p_a``,
    ``x4 = p_b`` [P], ``x3bar = x3 - v x4`` [P], ``x4bar = x5`` spool [L], with L, P the
    controller's length and pressure units.

    Parameters
    ----------
    params : EHAParams
        Nominal parameters (geometry, mass, valve, supply; the uncertain theta are passed to
        each call).
    length_unit, pressure_unit : str
        Keys of :data:`LENGTH_UNITS` and :data:`PRESSURE_UNITS`.
    tanh_k : float
        Slope ``k`` of the smoothed sign, Remark 3 [1/m] (SI; paper: 1000).
    f32_printed : bool
        Use ``f32`` as printed in (7), ``(h_1 + h_2)``, instead of ``(h_1 + v h_2)``, which is what
        model (6) gives for ``x3bar = p_a - v p_b``.
    sqrt_floor : float
        Smallest pressure drop under a square root of ``g_3`` [Pa]; keeps ``g_3 >= g_3min > 0``
        (Assumption 2) when a measured chamber pressure reaches ``p_s`` or ``p_r``.
    """

    def __init__(
        self,
        params: EHAParams,
        length_unit: str = "mm",
        pressure_unit: str = "MPa",
        tanh_k: float = 1000.0,
        f32_printed: bool = False,
        sqrt_floor: float = 1e4,
    ) -> None:
        p = params
        self.LS = LS = LENGTH_UNITS[length_unit]
        self.PS = PS = PRESSURE_UNITS[pressure_unit]
        self.Km = p.K / p.m
        self.inv_m = 1.0 / p.m
        self.g2 = p.A_a / p.m * LS / PS  # eq. (7) g_2 = A_a / m, in (L/s^2)/P
        self.v = p.v
        self.Aa, self.Ab = p.A_a, p.A_b
        self.V0a, self.V0b = p.V_0a, p.V_0b
        self.Vmin_a, self.Vmin_b = 0.05 * p.V_0a, 0.05 * p.V_0b
        self.ps, self.pr = p.p_s, p.p_r
        self.k = tanh_k / LS  # in 1/L
        self.vb2 = 1.0 if f32_printed else p.v  # weight of h_2 in f32
        self.floor = sqrt_floor
        self.g4 = p.K_sv * LS / p.T_sv  # eq. (7) g_4 = K_sv / T_sv, in L/(V s)
        self.inv_Tsv = 1.0 / p.T_sv
        self.theta_nominal = p.theta

    # -- geometry -----------------------------------------------------------------------------
    def volumes(self, x1: float) -> tuple[float, float]:
        """Chamber volumes ``V_0a + A_a y``, ``V_0b - A_b y`` [m^3] (kept above 5 % of V_0)."""
        y = x1 / self.LS
        return max(self.V0a + self.Aa * y, self.Vmin_a), max(self.V0b - self.Ab * y, self.Vmin_b)

    # -- eq. (7), second row ------------------------------------------------------------------
    def f21(self, x1: float) -> float:
        """``f_21 = -K x_1 / m`` [L/s^2]."""
        return -self.Km * x1

    def f22(self, x2: float) -> float:
        """``f_22 = -x_2 / m`` [L/(s kg)] (times ``theta_1 = b`` gives L/s^2)."""
        return -self.inv_m * x2

    # -- eq. (7), third row -------------------------------------------------------------------
    def f31(self, x1: float, x2: float) -> float:
        """``f_31 = -(h_1 A_a + h_2 A_b v) x_2 / beta_e`` [P/(s Pa)]."""
        va, vb = self.volumes(x1)
        return -self.PS * (self.Aa / va + self.v * self.Ab / vb) * x2 / self.LS

    def f32(self, x1: float, x3: float, x4: float) -> float:
        """``f_32 = -(x_3 - x_4)(h_1 + v h_2) / beta_e`` [P/m^3] (times ``theta_3`` [m^3/s])."""
        va, vb = self.volumes(x1)
        return -(x3 - x4) * (1.0 / va + self.vb2 / vb)

    def smooth_sign(self, x5: float) -> tuple[float, float]:
        """``(s1bar, s2bar) = ((1 + tanh(k x4bar)) / 2, (1 - tanh(k x4bar)) / 2)``, Remark 3."""
        t = math.tanh(self.k * x5)
        return 0.5 * (1.0 + t), 0.5 * (1.0 - t)

    def _roots(self, x3: float, x4: float) -> tuple[float, float, float, float]:
        pa, pb, fl = x3 / self.PS, x4 / self.PS, self.floor
        return (math.sqrt(max(self.ps - pa, fl)), math.sqrt(max(pb - self.pr, fl)),
                math.sqrt(max(pa - self.pr, fl)), math.sqrt(max(self.ps - pb, fl)))

    def g3(self, x1: float, x3: float, x4: float, x5: float) -> float:
        """``g_3`` of eq. (7) with the smoothed sign [P s^-1 per (theta_4 L)], always > 0."""
        va, vb = self.volumes(x1)
        s1, s2 = self.smooth_sign(x5)
        r1, r2, r3, r4 = self._roots(x3, x4)
        v = self.v
        return self.PS / self.LS * (s1 * (r1 / va + v * r2 / vb) + s2 * (r3 / va + v * r4 / vb))

    def pressure_terms(
        self, x1: float, x2: float, x3: float, x4: float, x5: float
    ) -> tuple[float, float, float]:
        """``(f31, f32, g3)`` in one pass (the chamber volumes computed once)."""
        y = x1 / self.LS
        va = self.V0a + self.Aa * y
        vb = self.V0b - self.Ab * y
        va = va if va > self.Vmin_a else self.Vmin_a
        vb = vb if vb > self.Vmin_b else self.Vmin_b
        v, PS, LS = self.v, self.PS, self.LS
        f31 = -PS * (self.Aa / va + v * self.Ab / vb) * x2 / LS
        f32 = -(x3 - x4) * (1.0 / va + self.vb2 / vb)
        t = math.tanh(self.k * x5)
        pa, pb, fl = x3 / PS, x4 / PS, self.floor
        d1, d2, d3, d4 = self.ps - pa, pb - self.pr, pa - self.pr, self.ps - pb
        r1 = math.sqrt(d1 if d1 > fl else fl)
        r2 = math.sqrt(d2 if d2 > fl else fl)
        r3 = math.sqrt(d3 if d3 > fl else fl)
        r4 = math.sqrt(d4 if d4 > fl else fl)
        g3 = PS / LS * 0.5 * ((1.0 + t) * (r1 / va + v * r2 / vb) + (1.0 - t) * (r3 / va + v * r4 / vb))
        return f31, f32, g3

    # -- model rates (nominal theta) used by QLF-DOB's chain rule ------------------------------
    def chamber_rates(
        self, x1: float, x2: float, x3: float, x4: float, x5: float, theta: tuple[float, ...]
    ) -> tuple[float, float]:
        """Model ``(dx3/dt, dx4/dt)`` [P/s] of eq. (6) (with eq. (2)'s rod-side sign), smoothed sign."""
        va, vb = self.volumes(x1)
        s1, s2 = self.smooth_sign(x5)
        r1, r2, r3, r4 = self._roots(x3, x4)
        beta, th3, th4 = theta[1], theta[2], theta[3]
        y_dot = x2 / self.LS
        xv = x5 / self.LS
        leak = th3 / beta * (x3 - x4) / self.PS  # C_tl (p_a - p_b) [m^3/s]
        kq = th4 / beta
        qa = kq * xv * (s1 * r1 + s2 * r3)
        qb = kq * xv * (s1 * r2 + s2 * r4)
        dpa = beta / va * (qa - self.Aa * y_dot - leak)
        dpb = beta / vb * (self.Ab * y_dot + leak - qb)
        return dpa * self.PS, dpb * self.PS

    def df31(self, x1: float, x2: float, x1dot: float, x2dot: float) -> float:
        """Time derivative of ``f_31`` along ``(x1dot, x2dot)``."""
        va, vb = self.volumes(x1)
        h = self.Aa / va + self.v * self.Ab / vb
        dh = (-self.Aa * self.Aa / (va * va) + self.v * self.Ab * self.Ab / (vb * vb)) / self.LS
        return -self.PS / self.LS * (dh * x1dot * x2 + h * x2dot)

    def df32(self, x1: float, x3: float, x4: float, x1dot: float, x3dot: float, x4dot: float) -> float:
        """Time derivative of ``f_32`` along the given state rates."""
        va, vb = self.volumes(x1)
        j = 1.0 / va + self.vb2 / vb
        dj = (-self.Aa / (va * va) + self.vb2 * self.Ab / (vb * vb)) / self.LS
        return -(x3dot - x4dot) * j - (x3 - x4) * dj * x1dot

    def dg3(self, x1: float, x3: float, x4: float, x5: float,
            x1dot: float, x3dot: float, x4dot: float, x5dot: float) -> float:
        """Time derivative of ``g_3`` along the given state rates (floors have zero slope)."""
        va, vb = self.volumes(x1)
        t = math.tanh(self.k * x5)
        s1, s2 = 0.5 * (1.0 + t), 0.5 * (1.0 - t)
        ds1 = 0.5 * self.k * (1.0 - t * t) * x5dot
        r1, r2, r3, r4 = self._roots(x3, x4)
        pa, pb, fl, PS = x3 / self.PS, x4 / self.PS, self.floor, self.PS
        # d sqrt(q)/dt = qdot / (2 sqrt(q)), zero where the floor is active
        dpa, dpb = x3dot / PS, x4dot / PS
        d1 = -dpa / (2 * r1) if self.ps - pa > fl else 0.0
        d2 = dpb / (2 * r2) if pb - self.pr > fl else 0.0
        d3 = dpa / (2 * r3) if pa - self.pr > fl else 0.0
        d4 = -dpb / (2 * r4) if self.ps - pb > fl else 0.0
        v = self.v
        dva, dvb = self.Aa * x1dot / self.LS, -self.Ab * x1dot / self.LS
        a = r1 / va + v * r2 / vb
        b = r3 / va + v * r4 / vb
        da = d1 / va - r1 * dva / (va * va) + v * (d2 / vb - r2 * dvb / (vb * vb))
        db = d3 / va - r3 * dva / (va * va) + v * (d4 / vb - r4 * dvb / (vb * vb))
        return PS / self.LS * (ds1 * a + s1 * da - ds1 * b + s2 * db)


class DisturbanceObserver:
    """Disturbance observer, eqs. (8)-(9): ``d_hat = K_d (x_2 - xi)``.

    ``xi`` is advanced by forward Euler over the control period ``dt`` with the inputs held,
    ``xi += dt * (f21 + theta1_hat f22 + g2 x3bar + d_hat)``, with the gain ``K_d`` of (8)
    replaced by its discrete equivalent ``L = (1 - exp(-K_d dt)) / dt`` so that, for a constant
    disturbance and exact model, ``d - d_hat`` shrinks by ``exp(-K_d dt)`` every sample
    (``L -> K_d`` as ``dt -> 0``).

    Parameters
    ----------
    K_d : float
        Observer gain [1/s].
    dt : float
        Control period [s].
    init_at_rest : bool
        Start from ``d_hat = -a_known`` (the disturbance that holds a resting actuator still),
        instead of ``d_hat = 0`` (``xi(0) = x_2(0)``; the paper does not give ``xi(0)``).
    """

    def __init__(self, K_d: float, dt: float, init_at_rest: bool = False) -> None:
        self.K_d = K_d
        self.dt = dt
        self.init_at_rest = init_at_rest
        self.L = (1.0 - math.exp(-K_d * dt)) / dt if K_d > 0.0 else 0.0
        self.xi: float | None = None
        self.d_hat = 0.0

    def reset(self) -> None:
        """Start again from ``xi = x_2`` (``d_hat = 0``) at the next update."""
        self.xi = None
        self.d_hat = 0.0

    def update(self, x2: float, a_known: float, hold: bool = False) -> float:
        """Return ``d_hat`` for the measured velocity ``x2``, then advance ``xi`` by one period.

        ``a_known = f21 + theta1_hat f22 + g2 x3bar``, the modelled acceleration of (9).
        ``hold`` (anti-windup) keeps ``d_hat`` at its last value: ``xi = x2 - d_hat / L``
        re-anchors the observer state on the measurement instead of integrating (9), so the
        innovation of a period in which the input saturated is not learnt as disturbance.
        """
        if self.xi is None:
            self.xi = x2 + (a_known / self.L if self.init_at_rest and self.L > 0.0 else 0.0)
        elif hold and self.L > 0.0:
            self.xi = x2 - self.d_hat / self.L
        self.d_hat = self.L * (x2 - self.xi)  # eq. (8)
        self.xi += self.dt * (a_known + self.d_hat)  # eq. (9)
        return self.d_hat


def project(theta: float, rate: float, lo: float, hi: float) -> float:
    """Projection operator, eq. (16): zero the rate that would push ``theta`` beyond a bound."""
    if theta >= hi and rate > 0.0:
        return 0.0
    if theta <= lo and rate < 0.0:
        return 0.0
    return rate


class ProjectedEstimator:
    """Projected adaptive law, eqs. (15)-(16), forward Euler at the control period.

    The update is ``theta <- clip(theta + dt * Proj(rate), lo, hi)``: (16) stops the motion at
    a bound, and the clip keeps a step that would cross a bound from inside on it, so the
    estimate never leaves ``[lo, hi]``.
    """

    def __init__(self, theta0: float, lo: float, hi: float, dt: float) -> None:
        if not lo <= theta0 <= hi:
            raise ValueError(f"initial estimate {theta0} outside its bounds [{lo}, {hi}]")
        self.theta0, self.lo, self.hi, self.dt = theta0, lo, hi, dt
        self.theta = theta0

    def reset(self) -> None:
        """Return to the initial estimate."""
        self.theta = self.theta0

    def update(self, rate: float) -> float:
        """Advance by one control period with the unprojected rate ``rate``; return the estimate."""
        r = project(self.theta, rate, self.lo, self.hi)
        self.theta = min(max(self.theta + self.dt * r, self.lo), self.hi)
        return self.theta


def consistent_theta(
    theta: list[float], r: tuple[float, ...], gamma: tuple[float, ...], lo: tuple[float, ...],
    hi: tuple[float, ...], rate: float = 0.0, iters: int = 8,
) -> list[float]:
    """Estimates ``theta`` moved, within ``[lo, hi]``, so that ``r . theta = rate`` where possible.

    The projected normalized-gradient step ``theta += (rate - r.theta) G r / (r' G r)`` with
    ``G = diag(gamma)`` (the adaptive law's own metric), repeated on the components not held at a
    bound; the result is the point of the box nearest (in ``G^-1``) to ``theta`` on the plane
    ``r . theta = rate``, or the box's closest point when the plane misses it.
    """
    th = list(theta)
    free = [True] * len(th)
    for _ in range(iters):
        err = rate - sum(ri * ti for ri, ti in zip(r, th, strict=True))
        den = sum(g * ri * ri for g, ri, f in zip(gamma, r, free, strict=True) if f)
        if den <= 0.0 or err == 0.0:
            break
        for i in range(len(th)):
            if free[i]:
                t = th[i] + err * gamma[i] * r[i] / den
                if t <= lo[i] or t >= hi[i]:
                    free[i] = False
                th[i] = min(max(t, lo[i]), hi[i])
    return th


class DynamicSurface:
    """First-order dynamic surface, eq. (14): ``tau alpha_dot + alpha = beta``, ``alpha(0) = beta(0)``.

    Sampled at the control period ``h`` with ``e = exp(-h / tau)``; two discretizations:

    * ``"zoh"`` (exact for ``beta`` held between samples): ``alpha_k = e alpha_{k-1} +
      (1 - e) beta_{k-1}``;
    * ``"foh"`` (exact for ``beta`` linear between samples, the closest sampled form of the
      continuous filter): ``alpha_k = e alpha_{k-1} + b0 beta_k + b1 beta_{k-1}`` with
      ``b0 = 1 - (tau/h)(1 - e)``, ``b1 = (tau/h)(1 - e) - e``.

    :meth:`update` takes ``beta_k`` and returns ``(alpha_k, S_k, alpha_dot_k)`` with the output
    error ``S = alpha - beta`` and ``alpha_dot = -S / tau`` (section III-C's definitions).
    For a ramp ``beta`` the ``"foh"`` form gives ``alpha_dot`` = the ramp's slope exactly; the
    ``"zoh"`` form overestimates it by ``h / (tau (1 - e))`` (1.58x at ``tau = h``).
    """

    def __init__(self, tau: float, h: float, discretization: str = "foh") -> None:
        if discretization not in ("zoh", "foh"):
            raise ValueError(f"discretization must be 'zoh' or 'foh', got {discretization!r}")
        if not (tau > 0.0 and h > 0.0):
            raise ValueError(f"tau and h must be > 0 (got tau={tau}, h={h})")
        self.tau, self.h, self.mode = tau, h, discretization
        e = math.exp(-h / tau)
        self.e = e
        if discretization == "zoh":
            self.b0, self.b1 = 0.0, 1.0 - e
        else:
            r = tau / h * (1.0 - e)
            self.b0, self.b1 = 1.0 - r, r - e
        self.reset()

    def reset(self) -> None:
        """Forget the state; the next input initializes ``alpha = beta``."""
        self.alpha: float | None = None
        self.beta_prev = 0.0

    def update(self, beta: float) -> tuple[float, float, float]:
        """Advance to the sample of ``beta``; return ``(alpha, S = alpha - beta, alpha_dot)``."""
        if self.alpha is None:
            self.alpha = beta
        else:
            self.alpha = self.e * self.alpha + self.b0 * beta + self.b1 * self.beta_prev
        self.beta_prev = beta
        s = self.alpha - beta
        return self.alpha, s, -s / self.tau

    def clamp(self, lo: float, hi: float) -> float:
        """Clamp the filter output into ``[lo, hi]`` (used for Remark 6's bound on ``alpha_2``)."""
        if self.alpha is not None:
            self.alpha = min(max(self.alpha, lo), hi)
        return self.alpha if self.alpha is not None else 0.0


def reg_inv(z: float, eps: float) -> float:
    """Bounded stand-in for ``1 / z``: ``z / (z^2 + eps^2)`` (odd, ``|.| <= 1 / (2 eps)``)."""
    return z / (z * z + eps * eps)


def blf_sym(z: float, k: float, floor: float = 1e-3) -> float:
    """``k^2 - z^2`` of the symmetric BLF ``ln(k^2 / (k^2 - z^2))``, kept ``>= floor k^2``.

    Inside the barrier it is exact; a sampled state at or beyond the barrier (possible in discrete
    time) gets the floor, so the barrier terms stay finite and keep their sign.
    """
    k2 = k * k
    return max(k2 - z * z, floor * k2)


def blf_asym(z: float, k_a: float, k_b: float, floor: float = 1e-3) -> tuple[float, float]:
    """Asymmetric BLF of ``z_3`` on ``(-k_a, k_b)``: ``(k^2 - z^2, k^2)`` with ``k = k_b`` if ``z > 0``.

    ``q(z) = 1`` for ``0 < z < k_b`` selects the right barrier (section III-C, ``mu``); the
    first value is floored as in :func:`blf_sym`.
    """
    k = k_b if z > 0.0 else k_a
    k2 = k * k
    return max(k2 - z * z, floor * k2), k2
