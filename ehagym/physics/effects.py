"""Real-bench effects of the coupled arm plant: seal friction, second-order spools, a finite supply.

Each effect is off by default; :class:`PlantEffects` holds one configuration for both actuators
and :func:`pack_effects` writes it into the arm kernels' packed vector
(:mod:`ehagym.physics.effect_kernels`; all zeros is the plant of eq. (2)-(6) bit for bit). The
equations are in ``docs/physics.md``:

- seal friction: ``F_f(v) = (F_c + (F_s - F_c) exp(-(v / v_s)^2)) tanh(v / v_eps)`` opposing the
  piston velocity, added to the viscous ``b y'`` of eq. (4);
- second-order spools instead of eq. (5): ``x_v'' = w^2 (K_sv u_c - x_v) - 2 zeta w x_v'``, the
  same input and travel saturation; one more state per actuator (the spool velocity);
- a finite supply: ``p_sup' = (Q_pump - Q_draw,upper - Q_draw,fore - Q_relief) / C`` with
  ``C = V_sup / beta_e + V_acc p_abs,s / p_abs^2`` (oil, isothermal gas) and a relief valve
  cracking at the nominal ``p_s``; eq. (2) then uses ``p_sup`` in place of ``p_s``. One state,
  shared by both valves.

Extra states follow the arm's ten: the spool velocities (upper, fore) [m/s] when the spools are
second order, then ``p_sup`` [Pa] when the supply is finite (:func:`extend_state`).

Examples
--------
>>> e = PlantEffects(coulomb_force=30.0, spool_frequency=377.0)
>>> e.on, e.n_extra
(True, 2)
>>> PlantEffects().on
False
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import model_validator
from pydantic.dataclasses import dataclass

from ehagym.physics import effect_kernels as _k
from ehagym.physics.params import CONFIG, EHAParams, bounded_field

__all__ = ["RANGES", "PlantEffects", "effect_error_scales", "extend_state", "pack_effects"]

_f = bounded_field


@dataclass(config=CONFIG)
class PlantEffects:
    """The coupled arm's real-bench effects, one configuration for both actuators (SI, all off).

    Attributes
    ----------
    coulomb_force : float
        Coulomb (sliding) seal friction force [N]; 0 turns friction off.
    static_force : float
        Breakaway (static) friction force [N], ``>= coulomb_force``; 0 means ``= coulomb_force``.
    stribeck_velocity : float
        Stribeck velocity [m/s]: the breakaway excess decays as ``exp(-(v / v_s)^2)``.
    friction_smoothing : float
        Width ``v_eps`` [m/s] of the ``tanh`` that replaces ``sign(v)`` near zero velocity.
    spool_frequency : float
        Spool natural frequency ``w`` [rad/s]; 0 keeps eq. (5) (first order).
    spool_damping : float
        Spool damping ratio ``zeta`` [-].
    pump_flow : float
        Fixed-displacement pump flow [m^3/s]; 0 keeps the ideal supply at ``p_s``.
    supply_volume : float
        Oil volume of hoses and valve block between pump and valves [m^3] (stiffness
        ``beta_e / V``).
    accumulator_volume : float
        Accumulator gas volume at ``p_s`` [m^3]; 0: none.
    relief_gain : float
        Relief valve's flow per pressure above the nominal ``p_s`` [m^3/(s Pa)].
    """

    coulomb_force: Annotated[float, _f(0.0, 0.0, 1e4, "Coulomb friction [N]", open_lo=False)] = 0.0
    static_force: Annotated[float, _f(0.0, 0.0, 1e4, "breakaway friction [N]", open_lo=False)] = 0.0
    stribeck_velocity: Annotated[float, _f(5e-3, 0.0, 1.0, "Stribeck velocity [m/s]")] = 5e-3
    friction_smoothing: Annotated[float, _f(1e-3, 0.0, 1.0, "tanh width of friction [m/s]")] = 1e-3
    spool_frequency: Annotated[
        float, _f(0.0, 0.0, 1e5, "spool natural frequency [rad/s]", open_lo=False)
    ] = 0.0
    spool_damping: Annotated[float, _f(0.7, 0.0, 10.0, "spool damping ratio [-]")] = 0.7
    pump_flow: Annotated[float, _f(0.0, 0.0, 1e-2, "pump flow [m^3/s]", open_lo=False)] = 0.0
    supply_volume: Annotated[float, _f(2e-4, 0.0, 1.0, "supply oil volume [m^3]", open_lo=False)] = 2e-4
    accumulator_volume: Annotated[
        float, _f(0.0, 0.0, 1.0, "accumulator gas volume at p_s [m^3]", open_lo=False)
    ] = 0.0
    relief_gain: Annotated[float, _f(1e-10, 0.0, 1e-6, "relief valve gain [m^3/(s Pa)]")] = 1e-10

    @model_validator(mode="after")
    def _check(self) -> PlantEffects:
        if self.static_force and self.static_force < self.coulomb_force:
            raise ValueError(f"static_force = {self.static_force} N must be >= coulomb_force = "
                             f"{self.coulomb_force} N (or 0: equal to it)")
        if self.pump_flow and not (self.supply_volume > 0.0 or self.accumulator_volume > 0.0):
            raise ValueError("a finite supply (pump_flow > 0) needs supply_volume > 0 or "
                             "accumulator_volume > 0")
        return self

    @property
    def friction(self) -> bool:
        """Whether seal friction is on."""
        return self.coulomb_force > 0.0 or self.static_force > 0.0

    @property
    def second_order_spool(self) -> bool:
        """Whether the spools are second order."""
        return self.spool_frequency > 0.0

    @property
    def finite_supply(self) -> bool:
        """Whether the supply is a pump into a finite volume (state ``p_sup``)."""
        return self.pump_flow > 0.0

    @property
    def on(self) -> bool:
        """Whether any effect is on."""
        return self.friction or self.second_order_spool or self.finite_supply

    @property
    def n_extra(self) -> int:
        """Extra states: 2 spool velocities (second-order spools) + 1 supply pressure."""
        return 2 * self.second_order_spool + self.finite_supply


#: Per field: ``(nominal, (low, high), source)``: the nominal is a bench value to test with, the
#: range a randomization interval. Sources are datasheet classes of the paper's hardware (Moog
#: D633 servo valve, Hoerbiger LB6-1610 cylinder with 16 mm bore, Takako TFH-315 fixed piston
#: pump, a direct relief valve), not quotes of a checked datasheet.
RANGES: dict[str, tuple[float, tuple[float, float], str]] = {
    "coulomb_force": (30.0, (15.0, 60.0), "datasheet class: small (16 mm bore) hydraulic cylinder "
                      "seals, breakaway pressure of a few bar over the bore area (Hoerbiger LB6-1610 class)"),
    "static_force": (40.0, (20.0, 80.0), "datasheet class: breakaway above sliding friction by "
                     "about a third for elastomer rod and piston seals"),
    "stribeck_velocity": (5e-3, (2e-3, 1e-2), "datasheet class: Stribeck velocities of hydraulic "
                          "cylinder seals, a few mm/s"),
    "friction_smoothing": (1e-3, (5e-4, 2e-3), "numerical: tanh width, well below the Stribeck "
                           "velocity"),
    "spool_frequency": (2 * np.pi * 60.0, (2 * np.pi * 40.0, 2 * np.pi * 80.0), "datasheet class: "
                        "direct-drive servo valve (Moog D633 class), -90 degree frequency of "
                        "some tens of Hz at full signal"),
    "spool_damping": (0.7, (0.5, 1.0), "datasheet class: servo-valve spool response, lightly "
                      "underdamped to critically damped"),
    "pump_flow": (1e-4, (3.75e-5, 3.3e-4), "datasheet class: small fixed piston pumps (Takako "
                  "TFH class, a few cm^3/rev at 1500 rpm: 2.25-20 L/min); Table I's leakage "
                  "(C_tl = 2.5e-11 m^3/(s Pa)) alone takes about 3 L/min at 20 bar, so the low end "
                  "starves the arm"),
    "supply_volume": (2e-4, (1e-4, 4e-4), "assumption: hoses and valve block between pump and "
                      "valves, a few tenths of a litre"),
    "accumulator_volume": (0.0, (0.0, 1e-4), "assumption: none on the bench; up to a 0.1 L gas "
                           "volume for studies"),
    "relief_gain": (1e-10, (5e-11, 2e-10), "datasheet class: direct relief valve pressure "
                    "override of a few bar at the pump's flow"),
}


def pack_effects(effects: PlantEffects | None, upper: EHAParams, out: NDArray[np.float64]) -> None:
    """Write ``effects`` into the effects block of an arm kernels' vector ``out`` in place.

    ``None`` or all effects off leaves the block at zero. The supply's oil stiffness uses the
    upper actuator's ``beta_e`` and its relief cracks at the upper actuator's ``p_s`` [Pa].
    """
    out[_k.E0:_k.E0 + _k.N_EFFECTS] = 0.0
    if effects is None:
        return
    e = effects
    if e.friction:
        out[_k.E_FRIC] = 1.0
        out[_k.E_FC] = e.coulomb_force
        out[_k.E_FS] = e.static_force if e.static_force > 0.0 else e.coulomb_force
        out[_k.E_VS] = e.stribeck_velocity
        out[_k.E_VEPS] = e.friction_smoothing
    if e.second_order_spool:
        out[_k.E_SPOOL] = 1.0
        out[_k.E_W] = e.spool_frequency
        out[_k.E_ZETA] = e.spool_damping
    if e.finite_supply:
        out[_k.E_SUP] = 1.0
        out[_k.E_QP] = e.pump_flow
        out[_k.E_COIL] = e.supply_volume / upper.beta_e
        out[_k.E_VACC] = e.accumulator_volume
        out[_k.E_PABS0] = upper.p_s + _k.P_ATM
        out[_k.E_PRELIEF] = upper.p_s
        out[_k.E_KREL] = e.relief_gain


def extend_state(x: ArrayLike, effects: PlantEffects | None, p_s: float) -> NDArray[np.float64]:
    """Append the effects' states to arm states ``x (..., 10)``: ``(..., 10 + n_extra)``.

    The spool velocities start at 0 [m/s], the supply pressure at ``p_s`` [Pa].
    """
    x = np.asarray(x, dtype=float)
    if effects is None or effects.n_extra == 0:
        return x.copy()
    extra = [np.zeros(x.shape[:-1] + (2,))] if effects.second_order_spool else []
    if effects.finite_supply:
        extra.append(np.full(x.shape[:-1] + (1,), float(p_s)))
    return np.concatenate([x, *extra], axis=-1)


def effect_error_scales(effects: PlantEffects | None) -> NDArray[np.float64]:
    """The error-controlled stepping's scales of the extra states, shape ``(n_extra,)`` [m/s, Pa]."""
    if effects is None:
        return np.zeros(0)
    scales = [_k.EFFECT_ERR_SCALE[0]] * 2 if effects.second_order_spool else []
    if effects.finite_supply:
        scales.append(_k.EFFECT_ERR_SCALE[1])
    return np.array(scales, dtype=float)
