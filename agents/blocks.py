"""Configuration and constants shared by the model-based controllers (QLF-DOB, BLF-DSC).

* :class:`BacksteppingConfig`: the config fields both laws share;
* :func:`model_params`: the nominal parameters with the controller's model mass;
* :func:`strict_feedback_constants`: the constants of the strict-feedback model, eq. (7), in the
  controller's unit system, as the compiled laws read them.

The per-step blocks themselves (the model functions of eq. (7) and their derivatives, the
disturbance observer (8)-(9) discretized so that the estimate error of a constant disturbance
decays exactly as ``exp(-K_d t)`` at the samples, the projected adaptive laws (15)-(16), the
dynamic surface (14) in two stated discretizations, the barrier helpers with bounded treatment of
their singular points) are compiled functions of :mod:`agents.kernels`.

Unit system
-----------
The controllers compute with lengths (position, velocity, spool) in ``length_unit`` and pressures
in ``pressure_unit`` (default mm and MPa); time in s, voltage in V. The uncertain parameters
``theta = (b, beta_e, beta_e C_tl, beta_e C_d w sqrt(2/rho))`` stay in SI (N s/m, Pa, m^3/s,
Pa m^2/(s sqrt(Pa))), the units of the paper's bounds and initial values; the regressors carry
the unit conversion, so that e.g. ``theta_2 * f31`` is a pressure rate in controller units.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field
from pydantic.dataclasses import dataclass as pydantic_dataclass

from agents.law import CONFIG_CFG
from ehagym.physics.params import EHAParams

#: A positive gain or weight (controller configs).
Pos = Annotated[float, Field(gt=0.0, le=1e20)]


@pydantic_dataclass(config=CONFIG_CFG)
class BacksteppingConfig:
    """Fields shared by the configs of the two model-based controllers (QLF-DOB, BLF-DSC).

    The unit system the law computes in, the model mass, the backstepping gains ``k1..k4`` and
    Lyapunov weights ``W1, W3, W4``, the smoothed sign's slope ``tanh_k`` [1/m], the ``f32``
    variant and the ``g3`` square-root floor [Pa]; each subclass documents them with its own.
    """

    length_unit: Literal["m", "mm"] = "mm"
    pressure_unit: Literal["Pa", "bar", "MPa"] = "MPa"
    m_model: Annotated[float, Field(gt=0.0, le=1e5)] | None = None
    k1: Pos = 5000.0
    k2: Pos = 500.0
    k3: Pos = 10.0
    k4: Pos = 1.0
    W1: Pos = 1.0
    W3: Pos = 1.0
    W4: Pos = 1.0
    tanh_k: Pos = 1000.0
    f32_printed: bool = False
    sqrt_floor: Annotated[float, Field(gt=0.0, le=1e6)] = 1e4

__all__ = [
    "LENGTH_UNITS",
    "PRESSURE_UNITS",
    "BacksteppingConfig",
    "BacksteppingKnobs",
    "Pos",
    "model_params",
    "strict_feedback_constants",
]

#: controller length units: factor from metres
LENGTH_UNITS = {"m": 1.0, "mm": 1e3}
#: controller pressure units: factor from pascals
PRESSURE_UNITS = {"Pa": 1.0, "bar": 1e-5, "MPa": 1e-6}


def model_params(params: EHAParams, m_model: float | None) -> EHAParams:
    """``params`` with the model's moving mass replaced by ``m_model`` [kg] (None: unchanged).

    The controllers' eq. (6) model lumps everything that moves with the rod into ``m``; on the arm
    that is the reflected link inertia (hundreds of kg at the shoulder), not the link mass
    ``m_1f`` / ``m_2f`` the paper prints (docs/controllers.md, "the arm's model mass").
    """
    return params if m_model is None else dataclasses.replace(params, m=float(m_model))


def strict_feedback_constants(
    params: EHAParams, length_unit: str = "mm", pressure_unit: str = "MPa", tanh_k: float = 1000.0,
    f32_printed: bool = False, sqrt_floor: float = 1e4,
) -> np.ndarray:
    """The constants of the strict-feedback model, eq. (7), as the kernels read them.

    Layout ``agents.kernels.SF_*`` (:data:`agents.kernels.N_SF` entries); arguments as the
    config fields of the same names.
    """
    from agents import kernels as K

    p = params
    LS = LENGTH_UNITS[length_unit]
    PS = PRESSURE_UNITS[pressure_unit]
    out = np.empty(K.N_SF)
    out[K.SF_LS], out[K.SF_PS] = LS, PS
    out[K.SF_KM] = p.K / p.m
    out[K.SF_INV_M] = 1.0 / p.m
    out[K.SF_G2] = p.A_a / p.m * LS / PS
    out[K.SF_V] = p.v
    out[K.SF_AA], out[K.SF_AB] = p.A_a, p.A_b
    out[K.SF_V0A], out[K.SF_V0B] = p.V_0a, p.V_0b
    out[K.SF_VMIN_A], out[K.SF_VMIN_B] = 0.05 * p.V_0a, 0.05 * p.V_0b
    out[K.SF_PS_SI], out[K.SF_PR_SI] = p.p_s, p.p_r
    out[K.SF_K] = tanh_k / LS
    out[K.SF_VB2] = 1.0 if f32_printed else p.v
    out[K.SF_FLOOR] = sqrt_floor
    out[K.SF_G4] = p.K_sv * LS / p.T_sv
    out[K.SF_INV_TSV] = 1.0 / p.T_sv
    return out


# ---- the search knobs of the model-based laws (``ehagym tune``) ----------------------------------
def _reflected() -> tuple[float, float]:
    from ehagym.physics.coupled import load_arm_plant_params, reflected_masses

    return reflected_masses(load_arm_plant_params())


def _tuning_controller(name: str) -> Any:
    """Controller ``name`` with its default config, built on the nominal arm the studies tune on."""
    from agents.base import make_controller
    from ehagym.evaluation.runner import make_env
    from ehagym.evaluation.tuning.plants import ENV_ID

    env = make_env(ENV_ID, {})
    try:
        return make_controller(name, env)
    finally:
        env.close()


@dataclasses.dataclass(frozen=True)
class BacksteppingKnobs:
    """The box knobs of a model-based law (its factory's ``knobs``): a point to a config and back.

    ``m_model``: ``"paper"`` (the paper's ``m_1f, m_2f``: the env's nominal masses) or
    ``"reflected"`` (:func:`ehagym.physics.coupled.reflected_masses` of the nominal arm), per
    actuator; ``tau`` sets the three filter constants; ``k_theta_scale`` multiplies the default
    per-actuator ``k_theta`` of law ``name``. Other names are config keys.
    """

    name: str

    def __call__(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The config (for :func:`agents.base.make_controller`) of the point ``params``."""
        cfg: dict[str, Any] = {}
        per: list[dict[str, Any]] = [{}, {}]
        for key, v in params.items():
            if key == "m_model":
                if v not in ("paper", "reflected"):
                    raise ValueError(f"m_model must be 'paper' or 'reflected', got {v!r}")
                masses = (None, None) if v == "paper" else _reflected()
                cfg["m_model"] = None
                for i in range(2):
                    per[i]["m_model"] = None if masses[i] is None else float(masses[i])
            elif key == "tau":
                cfg["tau"] = [float(v)] * 3
            elif key == "k_theta_scale":
                acts = _tuning_controller(self.name).actuators[:2]
                for i, kt in enumerate([float(k) for k in a.config.k_theta] for a in acts):
                    per[i]["k_theta"] = [float(v) * k for k in kt]
            else:
                cfg[key] = float(v) if isinstance(v, int | float) else v
        if any(per):
            cfg["per_actuator"] = per
        return cfg

    def defaults(self, controller: Any, box_params: Mapping[str, Any]) -> dict[str, Any]:
        """The point of the box that is ``controller`` (built with its default arm config).

        ``m_model`` is ``paper`` when the default leaves it unset, ``reflected`` when it holds the
        reflected masses (to 1e-5); ``tau`` its common value; ``k_theta_scale`` 1.

        Raises
        ------
        ValueError
            If the default is not a point of the box (unequal ``tau``, another ``m_model``).
        """
        per = [a.config for a in controller.actuators[:2]]
        base = per[0]
        out: dict[str, Any] = {}
        for key in box_params:
            if key == "m_model":
                ms = [c.m_model for c in per]
                if all(m is None for m in ms):
                    out[key] = "paper"
                elif all(m is not None for m in ms) and np.allclose(ms, _reflected(), rtol=1e-5):
                    out[key] = "reflected"
                else:
                    raise ValueError(f"{self.name}: default m_model {ms} is neither 'paper' nor 'reflected'")
            elif key == "tau":
                if len(set(base.tau)) != 1:
                    raise ValueError(f"{self.name}: default tau {base.tau} is not one value")
                out[key] = float(base.tau[0])
            elif key == "k_theta_scale":
                out[key] = 1.0
            else:
                out[key] = float(getattr(base, key))
        return out
