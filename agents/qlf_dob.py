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
    chamber_rates,
    consistent_theta3,
    df31,
    df32,
    dg3,
    f31,
    f32,
    g3,
    measurements,
    njit,
    normalized,
    observer_update,
    pmax,
    pmin,
)
from agents.law import (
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
    Y,
)

__all__ = ["QLFDOBConfig", "QLFDOBController", "qlf_dob", "qlf_dob_kernel", "qlf_dob_matched",
           "qlf_dob_paper", "qlf_dob_plain"]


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
        Observer start, ``"zero"`` or ``"rest"`` (see :func:`agents.kernels.observer_update`).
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


# ---- the compiled law ----------------------------------------------------------------------------
# Constants P (after the N_SF model constants of agents.kernels)
(C_K1, C_K2, C_K3, C_K4, C_W1, C_W3, C_C34, C_SGN, C_UMAX, C_KSV, C_AW, C_LO, C_HI, C_TH_MEAS, C_TMIN1,
 C_TMIN2, C_TMIN3, C_TMAX1, C_TMAX2, C_TMAX3, C_L, C_DT, C_AT_REST, C_AW_ALL,
 C_AW_INPUT) = range(N_SF, N_SF + 25)
N_P = N_SF + 25
# State S
S_FIRST, S_SAT, S_XI_SET, S_XI, S_DHAT, S_TH0, S_TH1, S_TH2, S_TH3, S_UCMD_SET, S_UCMD = range(11)
N_S = 11


@njit
def _qlf_law(m, p, s, sg):  # noqa: ANN001, ANN201
    """One step of one actuator (the module docstring's law): measurements ``m`` (SI), state ``s``."""
    LS, PS = p[SF_LS], p[SF_PS]
    x1, x2, x3, x4, x5 = m[Y] * LS, m[YDOT] * LS, m[P_A] * PS, m[P_B] * PS, m[X_V] * LS
    yd, yd1, yd2, yd3, yd4 = m[Y_D] * LS, m[YD1] * LS, m[YD2] * LS, m[YD3] * LS, m[YD4] * LS
    u_max = p[C_UMAX]
    u_prev = m[U_PREV] * u_max
    if s[S_FIRST] != 0.0:
        s[S_FIRST] = 0.0
        if p[C_TH_MEAS] != 0.0:
            th = np.empty(3)
            th[0], th[1], th[2] = s[S_TH1], s[S_TH2], s[S_TH3]
            lo = np.empty(3)
            hi = np.empty(3)
            lo[0], lo[1], lo[2] = p[C_TMIN1], p[C_TMIN2], p[C_TMIN3]
            hi[0], hi[1], hi[2] = p[C_TMAX1], p[C_TMAX2], p[C_TMAX3]
            consistent_theta3(th, f31(p, x1, x2), f32(p, x1, x3, x4), g3(p, x1, x3, x4, x5) * x5,
                              th[0] * th[0], th[1] * th[1], th[2] * th[2], lo, hi)
            s[S_TH1], s[S_TH2], s[S_TH3] = th[0], th[1], th[2]
    th1, th2, th3, th4 = s[S_TH0], s[S_TH1], s[S_TH2], s[S_TH3]
    g2, Km, im, v = p[SF_G2], p[SF_KM], p[SF_INV_M], p[SF_V]
    x3bar = x3 - v * x4
    f21, f22 = -Km * x1, -im * x2
    if p[C_AW_INPUT] != 0.0 and s[S_UCMD_SET] != 0.0 and abs(u_prev - s[S_UCMD]) > 0.01 * u_max:
        s[S_SAT] = 1.0  # the applied input was not the command
    d_hat = observer_update(s, S_XI_SET, S_XI, S_DHAT, p[C_L], p[C_DT], p[C_AT_REST] != 0.0, x2,
                            f21 + th1 * f22 + g2 * x3bar, s[S_SAT] != 0.0)  # (8)-(9)
    k1, k2, k3, k4, W1, W3 = p[C_K1], p[C_K2], p[C_K3], p[C_K4], p[C_W1], p[C_W3]
    # model rates along eq. (7), d_hat held
    a2 = f21 + th1 * f22 + g2 * x3bar + d_hat
    x3d, x4d = chamber_rates(p, x1, x2, x3, x4, x5, th2, th3, th4)
    x3bd = x3d - v * x4d
    x5d = (p[C_KSV] * u_prev - x5) * p[SF_INV_TSV]
    a2d = -Km * x2 - th1 * im * a2 + g2 * x3bd
    # step 1
    z1, z1d, z1dd, z1ddd = x1 - yd, x2 - yd1, a2 - yd2, a2d - yd3
    al1 = -k1 * z1 + yd1
    al1d, al1dd, al1ddd = -k1 * z1d + yd2, -k1 * z1dd + yd3, -k1 * z1ddd + yd4
    # step 2
    z2, z2d, z2dd = x2 - al1, a2 - al1d, a2d - al1dd
    al2 = (-k2 * z2 - f21 - th1 * f22 - W1 * z1 + p[C_SGN] * d_hat + al1d) / g2
    al2d = (-k2 * z2d + Km * x2 + th1 * im * a2 - W1 * z1d + al1dd) / g2
    al2dd = (-k2 * z2dd + Km * a2 + th1 * im * a2d - W1 * z1dd + al1ddd) / g2
    # step 3
    z3, z3d = x3bar - al2, x3bd - al2d
    a31, a32 = f31(p, x1, x2), f32(p, x1, x3, x4)
    a3 = g3(p, x1, x3, x4, x5)
    n = -k3 * z3 - g2 * z2 / W3 - th2 * a31 - th3 * a32 + al2d
    nd = (-k3 * z3d - g2 * z2d / W3 - th2 * df31(p, x1, x2, x2, a2)
          - th3 * df32(p, x1, x3, x4, x2, x3d, x4d) + al2dd)
    den = th4 * a3
    dden = th4 * dg3(p, x1, x3, x4, x5, x2, x3d, x4d, x5d)
    al3 = n / den
    al3d = (nd * den - n * dden) / (den * den)
    z4 = x5 - al3
    # step 4
    f4 = -p[SF_INV_TSV] * x5
    u = (-k4 * z4 - p[C_C34] * th4 * a3 * z3 - f4 + al3d) / p[SF_G4]
    if p[C_AW] != 0.0:
        out_b = p[C_AW_ALL] != 0.0 and not (p[C_LO] < x3bar < p[C_HI])
        s[S_SAT] = 1.0 if (u <= -u_max or u >= u_max or out_b) else 0.0
    u = pmin(pmax(u, -u_max), u_max)
    s[S_UCMD] = u
    s[S_UCMD_SET] = 1.0
    vals = (z1, z2, z3, z4, al1, al2, al3, al1d, al2d, al3d, d_hat, u)
    for q in range(12):
        sg[q] = vals[q]
    return u


@njit
def qlf_dob_kernel(obs, envs, starts, P, S, S0, out, sig):  # noqa: ANN001, ANN201 - kernel signature
    """The QLF-DOB law over a batch (signature in :mod:`agents.kernels`)."""
    m = np.empty(NF)
    for r in range(envs.shape[0]):
        i = begin_row(envs, starts, S, S0, r)
        for j in range(P.shape[1]):
            u = _qlf_law(measurements(obs, r, j, m), P[i, j], S[i, j], sig[r, j])
            out[r, j] = normalized(u, P[i, j, C_UMAX])


class QLFDOBController(ActuatorController):
    """QLF-DOB controller of one actuator (see the module docstring)."""

    signals = ("z1", "z2", "z3", "z4", "alpha1", "alpha2", "alpha3", "alpha1_dot", "alpha2_dot",
               "alpha3_dot", "d_hat", "u")
    kernel = qlf_dob_kernel

    def _units(self) -> dict[str, float]:
        L, P = 1.0 / LENGTH_UNITS[self.config.length_unit], 1.0 / PRESSURE_UNITS[self.config.pressure_unit]
        return {"z1": L, "z2": L, "z3": P, "z4": L, "alpha1": L, "alpha2": P, "alpha3": L,
                "alpha1_dot": L, "alpha2_dot": P, "alpha3_dot": L, "d_hat": L}

    def constants(self) -> NDArray[np.float64]:
        """The model constants and the law's (layout ``C_*`` of this module)."""
        c: QLFDOBConfig = self.config
        params, dt = self.params, self.dt
        p = np.zeros(N_P)
        p[:N_SF] = strict_feedback_constants(model_params(params, c.m_model), c.length_unit, c.pressure_unit,
                                             c.tanh_k, c.f32_printed, c.sqrt_floor)
        PS = p[SF_PS]
        vals = {
            C_K1: c.k1, C_K2: c.k2, C_K3: c.k3, C_K4: c.k4, C_W1: c.W1, C_W3: c.W3, C_C34: c.W3 / c.W4,
            C_SGN: -1.0 if c.d_hat_sign == "corrected" else 1.0, C_UMAX: params.u_max,
            C_KSV: params.K_sv * p[SF_LS], C_AW: c.anti_windup,
            C_LO: self.x3bar_bounds[0] * PS, C_HI: self.x3bar_bounds[1] * PS,
            C_TH_MEAS: c.theta_init == "measured", C_DT: dt,
            C_L: (1.0 - math.exp(-c.K_d * dt)) / dt if c.K_d > 0.0 else 0.0, C_AT_REST: c.do_init == "rest",
            C_AW_ALL: c.anti_windup_on == "all", C_AW_INPUT: c.anti_windup and c.anti_windup_on == "input",
        }
        for i in range(3):
            vals[C_TMIN1 + i] = c.theta_min[i + 1]
            vals[C_TMAX1 + i] = c.theta_max[i + 1]
        for k, val in vals.items():
            p[k] = float(val)
        return p

    def initial_state(self) -> NDArray[np.float64]:
        """First-step flag set, observer unset, ``theta_bar`` = the config's (or the nominal) theta."""
        s = np.zeros(N_S)
        s[S_FIRST] = 1.0
        c = self.config
        s[S_TH0:S_TH3 + 1] = tuple(c.theta) if c.theta is not None else self.params.theta
        return s


def _declare(name: str, config_file: str, doc: str, **kw: Any) -> Law:
    return declare(name, QLFDOBController, QLFDOBConfig, config_file, doc, knobs=BacksteppingKnobs(name),
                   **kw)


# the named controllers of this law (entry points of ``ehagym.controllers`` in pyproject.toml)
qlf_dob = _declare("qlf_dob", "qlf_dob_tuned.yaml", "QLF-DOB baseline, eq. (23), tuned", box="qlf_dob.yaml",
                   reproduce=Reproduction("QLFDOB", study="qlf_dob"))
qlf_dob_plain = _declare("qlf_dob_plain", "qlf_dob_plain.yaml",
                         "QLF-DOB without start-up and saturation handling (ablation)")
qlf_dob_paper = _declare("qlf_dob_paper", "qlf_dob_paper.yaml", "eq. (23) with the printed gains")
qlf_dob_matched = _declare("qlf_dob_matched", "qlf_dob_matched.yaml",
                           "eq. (23) with BLF-DSC's linearized poles", reproduce=Reproduction("QLFDOB"))
