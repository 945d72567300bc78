"""Seeded randomization of the arm plant: uncertain parameters, payload, supply, tip loads.

:func:`draw` takes a :class:`numpy.random.Generator` and returns a plain dict (floats, strings and
lists of floats only: picklable, JSON-able) describing one plant and its tip-load disturbance,
with the feasibility margin of :mod:`ehagym.scenario.feasibility` for the paper's references.
:func:`plant_from_draw` rebuilds the :class:`~ehagym.physics.coupled.ArmPlantParams` and
:func:`tip_force` evaluates the disturbance (a :class:`~ehagym.scenario.loads.VectorLoad` dict,
the one load family of both envs) at any time, both deterministic from the dict alone, so
``env.reset(options={"episode": ...})`` can replay a draw exactly.

Drawn per actuator (independently): the paper's four uncertain parameters
``theta = (b, beta_e, beta_e C_tl, beta_e C_d w sqrt(2/rho))``, uniform inside ranges that lie
within the paper's bounds (section IV). Drawn once: the payload mass, the supply pressure and a
tip load of one of the kinds ``none``, ``constant``, ``step``, ``sinusoid``, ``smooth_random``.
The default ranges (:class:`RandomizationConfig`) keep at least 95 % of the draws feasible; the
measured share is in ``docs/arm.md``. The viscous friction ``b`` sets the binding limit (the
forearm's rod side), which is why its default range stops short of the paper's 3000 N s/m;
:meth:`RandomizationConfig.paper_bounds` gives the paper's full ranges (a larger share infeasible).

Named presets (:data:`PRESETS`, :func:`preset`), selectable by name from the environments
(``randomize="paper_bounds"`` or ``randomization="paper_bounds"``):

``default``       :class:`RandomizationConfig` as is (``b`` 1500-2500 N s/m).
``paper_bounds``  the paper's full theta bounds :data:`PAPER_THETA_BOUNDS` for both actuators
                  (``b`` 1500-3000 N s/m, ``beta_e`` 2e8-3e8 Pa, ``beta_e C_tl`` 5e-3-6e-3 m^3/s,
                  ``beta_e K_q`` 1e5-2e5), payload, supply and tip loads as ``default``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator
from pydantic.dataclasses import dataclass

from ehagym.physics.arm import ArmParams
from ehagym.physics.coupled import ArmPlantParams, load_arm_plant_params
from ehagym.physics.params import (
    CONFIG,
    PAPER_CONFIG,
    EHAParams,
    ParameterError,
    SpecError,
    in_range,
    load_yaml,
    params_from_dict,
    valid_range,
)
from ehagym.scenario import loads
from ehagym.scenario.feasibility import PAPER_PERIOD, ReferenceLike, feasibility_report, paper_reference

__all__ = [
    "LOAD_KINDS",
    "PAPER_THETA_BOUNDS",
    "PRESETS",
    "RandomizationConfig",
    "draw",
    "draw_many",
    "draw_theta",
    "load_randomization_config",
    "nominal_draw",
    "plant_from_draw",
    "preset",
    "resolve_randomization",
    "resolve_randomize",
    "tip_force",
]

Array = NDArray[np.float64]
Range = tuple[float, float]

#: The paper's bounds of ``(b, beta_e, beta_e C_tl, beta_e K_q)`` (section IV), SI.
PAPER_THETA_BOUNDS: dict[str, Range] = {
    "b": (1500.0, 3000.0),
    "beta_e": (2e8, 3e8),
    "beta_e_C_tl": (5e-3, 6e-3),
    "beta_e_K_q": (1e5, 2e5),
}
#: The plant parameter each drawn range is checked against at construction (its valid range).
_PLANT_FIELDS: dict[str, tuple[type, str]] = {
    "b": (EHAParams, "b"),
    "beta_e": (EHAParams, "beta_e"),
    "m_payload": (ArmParams, "m_payload"),
    "p_s": (EHAParams, "p_s"),
}
#: Tip-load kinds, in the order of :attr:`RandomizationConfig.load_weights`.
LOAD_KINDS = ("none", "constant", "step", "sinusoid", "smooth_random")
#: Number of sine components of a ``smooth_random`` load.
N_SMOOTH = 4



def _range(default: Range, doc: str) -> Any:
    return Field(default=default, description=doc)


@dataclass(config=CONFIG)
class RandomizationConfig:
    """Ranges of the randomized quantities (uniform draws), SI.

    Attributes
    ----------
    b : (float, float)
        Viscous damping range [N s/m] (default 1500-2500; paper bounds 1500-3000).
    beta_e : (float, float)
        Bulk modulus range [Pa] (paper: 2e8-3e8).
    beta_e_C_tl : (float, float)
        Range of ``beta_e C_tl`` [m^3/s] (paper: 5e-3 to 6e-3).
    beta_e_K_q : (float, float)
        Range of ``beta_e C_d w sqrt(2/rho)`` [m^2 Pa/(s sqrt(Pa))] (paper: 1e5 to 2e5).
    m_payload : (float, float)
        Payload mass range [kg] (default 0.5-1.5 around the paper's 1 kg).
    p_s : (float, float)
        Supply pressure range, gauge [Pa] (default 38-42 bar around Table I's 40 bar).
    load_weights : (float, float, float, float, float)
        Relative probabilities of the tip-load kinds :data:`LOAD_KINDS` [-].
    load_amplitude : float
        Largest tip-load magnitude per axis [N] (default 5 N, about half the payload's weight).
    load_frequency : (float, float)
        Frequency range of ``sinusoid`` and ``smooth_random`` loads [Hz].
    horizon : float
        Episode length over which step times are drawn and feasibility is checked [s]
        (default 10 s, the common period of the paper's references).
    """

    b: Annotated[Range, _range((1500.0, 2500.0), "viscous damping [N s/m]")] = (1500.0, 2500.0)
    beta_e: Annotated[Range, _range((2e8, 3e8), "bulk modulus [Pa]")] = (2e8, 3e8)
    beta_e_C_tl: Annotated[Range, _range((5e-3, 6e-3), "beta_e C_tl [m^3/s]")] = (5e-3, 6e-3)
    beta_e_K_q: Annotated[Range, _range((1e5, 2e5), "beta_e K_q [SI]")] = (1e5, 2e5)
    m_payload: Annotated[Range, _range((0.5, 1.5), "payload mass [kg]")] = (0.5, 1.5)
    p_s: Annotated[Range, _range((38e5, 42e5), "supply pressure [Pa]")] = (38e5, 42e5)
    load_weights: tuple[float, float, float, float, float] = (0.2, 0.2, 0.2, 0.2, 0.2)
    load_amplitude: Annotated[float, Field(default=5.0, ge=0.0, le=1e3, description="[N]")] = 5.0
    load_frequency: Annotated[Range, _range((0.1, 2.0), "load frequency [Hz]")] = (0.1, 2.0)
    horizon: Annotated[float, Field(default=PAPER_PERIOD, gt=0.0, le=1e4, description="[s]")] = PAPER_PERIOD

    @model_validator(mode="after")
    def _check(self) -> RandomizationConfig:
        for name in ("b", "beta_e", "beta_e_C_tl", "beta_e_K_q", "m_payload", "p_s", "load_frequency"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{name}: need low <= high (got {lo}, {hi})")
        for name, (plo, phi) in PAPER_THETA_BOUNDS.items():
            lo, hi = getattr(self, name)
            if lo < plo or hi > phi:
                raise ValueError(f"{name}: range ({lo}, {hi}) leaves the paper's bounds ({plo}, {phi})")
        for name, (cls, field) in _PLANT_FIELDS.items():
            lo, hi = getattr(self, name)
            if not (in_range(cls, field, lo) and in_range(cls, field, hi)):
                raise ValueError(f"{name}: range ({lo}, {hi}) leaves the valid range "
                                 f"{valid_range(cls, field)} of {cls.__name__}.{field}")
        if self.load_frequency[0] <= 0.0:
            raise ValueError("load_frequency must be > 0")
        w = self.load_weights
        if min(w) < 0.0 or sum(w) <= 0.0:
            raise ValueError(f"load_weights must be >= 0 with a positive sum (got {w})")
        return self

    @classmethod
    def paper_bounds(cls, **changes: Any) -> RandomizationConfig:
        """Use the paper's full theta bounds (``b`` up to 3000 N s/m), other ranges as the default."""
        return cls(**{**PAPER_THETA_BOUNDS, **changes})


#: Names of the randomization presets (see the module docstring), in documentation order.
PRESETS: tuple[str, ...] = ("default", "paper_bounds")


def preset(name: str, **changes: Any) -> RandomizationConfig:
    """Return the :class:`RandomizationConfig` of the preset ``name`` with ``changes`` applied.

    Parameters
    ----------
    name : str
        One of :data:`PRESETS`.
    **changes
        Fields of :class:`RandomizationConfig` replacing the preset's (e.g. ``horizon``).

    Raises
    ------
    ValueError
        On an unknown preset name (the valid ones are listed) or an invalid change.
    """
    if name == "default":
        return RandomizationConfig(**changes)
    if name == "paper_bounds":
        return RandomizationConfig.paper_bounds(**changes)
    raise ValueError(f"unknown randomization preset {name!r}; valid presets are {list(PRESETS)}")


# ---- an env's randomize / randomization ------------------------------------------------------


def resolve_randomize(randomize: Any) -> tuple[bool, str | None]:
    """Split an env's ``randomize`` into ``(randomize, preset name or None)``.

    ``randomize`` is a bool or a preset name of :data:`PRESETS`
    (a name means ``True`` with that preset's ranges); anything else raises :class:`ValueError`.
    """
    if isinstance(randomize, str):
        if randomize not in PRESETS:
            raise ValueError(
                f"randomize must be a bool or a randomization preset {list(PRESETS)}, got {randomize!r}"
            )
        return True, randomize
    if not isinstance(randomize, bool | np.bool_ | int) or randomize not in (0, 1):
        raise ValueError(
            f"randomize must be a bool or a randomization preset {list(PRESETS)}, got {randomize!r}"
        )
    return bool(randomize), None


def resolve_randomization(
    spec: Any, episode_length: float, named: str | None = None
) -> RandomizationConfig:
    """The arm's draw ranges from ``randomization`` (None, a preset name or a dict of fields).

    A dict may name its base preset under ``"preset"``; ``named`` is the one named by
    ``randomize`` (a different one here is an error). The ``horizon`` defaults to ``episode_length``.
    """
    if isinstance(spec, str):
        spec = {"preset": spec}
    if spec is None:
        spec = {}
    if not isinstance(spec, dict):
        raise ValueError(
            f"randomization must be None, a preset name {list(PRESETS)}, a dict or a RandomizationConfig, "
            f"got {type(spec).__name__}"
        )
    data = dict(spec)
    name = data.pop("preset", named if named is not None else "default")
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"randomization preset must be one of {list(PRESETS)}, got {name!r}")
    if named is not None and name != named:
        raise ValueError(f"randomize={named!r} and randomization preset {name!r} disagree; give one")
    if not data:
        return preset(name, horizon=episode_length)
    base = dataclasses.asdict(preset(name, horizon=episode_length))
    try:
        return params_from_dict(RandomizationConfig, {**base, **data}, where="randomization")
    except SpecError as err:
        raise ValueError(f"{err} (or 'preset', one of {list(PRESETS)})") from None


def load_randomization_config(path: str | Path | Traversable = PAPER_CONFIG) -> RandomizationConfig:
    """Load :class:`RandomizationConfig` from the ``randomization:`` section of a YAML config.

    Pressures may be given in bar with the key ``p_s_bar``. A missing file or section gives the
    defaults.

    Raises
    ------
    ParameterError
        On an unknown key, wrong type or out-of-range value.
    """
    path = Path(path) if isinstance(path, str | os.PathLike) else path
    data = dict((load_yaml(path) if path.is_file() else {}).get("randomization") or {})
    if "p_s_bar" in data:
        if "p_s" in data:
            raise ParameterError(f"{path}:randomization: give p_s or p_s_bar, not both")
        data["p_s"] = tuple(1e5 * float(v) for v in data.pop("p_s_bar"))
    return params_from_dict(RandomizationConfig, data, where=f"{path}:randomization")


# ---- tip loads -------------------------------------------------------------------------------
def _draw_load(rng: np.random.Generator, cfg: RandomizationConfig) -> loads.VectorLoad:
    """A tip load of one of :data:`LOAD_KINDS` (world frame ``(f_x, f_y)``, N), drawn from ``rng``."""
    w = np.asarray(cfg.load_weights, dtype=float)
    kind = LOAD_KINDS[int(rng.choice(len(LOAD_KINDS), p=w / w.sum()))]
    amp = cfg.load_amplitude
    f_lo, f_hi = cfg.load_frequency
    if kind == "none":
        return loads.NO_TIP_LOAD
    if kind == "smooth_random":  # a sum of N_SMOOTH sines per axis, amplitudes scaled so |f| <= amp per axis
        axes = []
        for _ in ("x", "y"):
            a = rng.uniform(0.0, 1.0, N_SMOOTH)
            a *= rng.uniform(0.0, amp) / a.sum()
            freq = rng.uniform(f_lo, f_hi, N_SMOOTH)
            phase = rng.uniform(0.0, 2.0 * math.pi, N_SMOOTH)
            axes.append(loads.SineSumLoad(amplitudes=tuple(float(v) for v in a),
                                          frequencies=tuple(float(v) for v in freq),
                                          phases=tuple(float(v) for v in phase)))
        return loads.VectorLoad(components=tuple(axes))
    f = (float(rng.uniform(-amp, amp)), float(rng.uniform(-amp, amp)))
    if kind == "constant":
        return loads.VectorLoad(components=tuple(loads.ConstantLoad(v) for v in f))
    if kind == "step":
        t_step = float(rng.uniform(0.0, cfg.horizon))
        return loads.VectorLoad(components=tuple(
            loads.StepLoad(time=t_step, before=0.0, after=v, rise_time=0.0) for v in f))
    frequency, phase = float(rng.uniform(f_lo, f_hi)), float(rng.uniform(0.0, 2.0 * math.pi))
    return loads.VectorLoad(components=tuple(
        loads.SineLoad(offset=0.0, amplitude=v, frequency=frequency, phase=phase) for v in f))


def tip_force(load: loads.Load | dict[str, Any], t: ArrayLike) -> Array:
    """Tip force [N] (world frame) of a tip load (a draw's ``"load"``) at ``t`` [s]: ``t.shape + (2,)``."""
    return np.moveaxis(loads.load_from_dict(load).evaluate(t), 0, -1)


# ---- plants ----------------------------------------------------------------------------------
_THETA_KEYS = ("b", "beta_e", "beta_e_C_tl", "beta_e_K_q")


def plant_from_draw(d: dict[str, Any], base: ArmPlantParams | None = None) -> ArmPlantParams:
    """Build the plant of a draw: ``base`` (default :func:`load_arm_plant_params`) with its values."""
    base = base if base is not None else load_arm_plant_params()
    theta_u = tuple(float(d["upper"][k]) for k in _THETA_KEYS)
    theta_f = tuple(float(d["fore"][k]) for k in _THETA_KEYS)
    plant = base.with_supply(float(d["p_s"])).with_payload(float(d["m_payload"]))
    return plant.with_theta(theta_u, theta_f)  # type: ignore[arg-type]


def _with_margin(
    d: dict[str, Any], base: ArmPlantParams | None, horizon: float, reference: ReferenceLike
) -> dict[str, Any]:
    plant = plant_from_draw(d, base)
    load = loads.load_from_dict(d["load"])
    rep = feasibility_report(plant, reference, lambda t: tip_force(load, t), t_end=horizon)
    d["feasibility_margin"] = rep.margin
    d["feasibility_margins"] = [float(v) for v in rep.margins]
    d["feasible"] = bool(rep.margin > 0.0)
    return d


def nominal_draw(
    base: ArmPlantParams | None = None,
    horizon: float = PAPER_PERIOD,
    reference: ReferenceLike = paper_reference,
) -> dict[str, Any]:
    """Describe the nominal plant (``base``'s values, no tip load) in :func:`draw`'s format."""
    base = base if base is not None else load_arm_plant_params()
    d: dict[str, Any] = {
        "upper": dict(zip(_THETA_KEYS, (float(v) for v in base.upper.theta), strict=True)),
        "fore": dict(zip(_THETA_KEYS, (float(v) for v in base.fore.theta), strict=True)),
        "m_payload": float(base.m_payload),
        "p_s": float(base.upper.p_s),
        "load": loads.NO_TIP_LOAD.to_dict(),
    }
    return _with_margin(d, base, horizon, reference)


def draw_theta(rng: np.random.Generator, config: RandomizationConfig) -> dict[str, float]:
    """One actuator's uncertain parameters ``{"b", "beta_e", "beta_e_C_tl", "beta_e_K_q"}`` (SI).

    Each uniform over its range of ``config``, drawn from ``rng`` in this order: the one draw of
    theta the single EHA and each actuator of the arm make.
    """
    return {k: float(rng.uniform(*getattr(config, k))) for k in _THETA_KEYS}


def draw(
    rng: np.random.Generator,
    config: RandomizationConfig | None = None,
    base: ArmPlantParams | None = None,
    reference: ReferenceLike = paper_reference,
) -> dict[str, Any]:
    """Draw one randomized plant and tip load.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of every random number (a fixed draw order: upper theta, fore theta, payload,
        supply, load).
    config : RandomizationConfig, optional
        Ranges (default :class:`RandomizationConfig`).
    base : ArmPlantParams, optional
        Nominal plant the draw modifies (default :func:`load_arm_plant_params`).
    reference : callable or pair
        Reference for the feasibility margin (default the paper's sines; see
        :func:`ehagym.scenario.feasibility.as_reference`).

    Returns
    -------
    dict
        ``upper``/``fore``: ``{"b", "beta_e", "beta_e_C_tl", "beta_e_K_q"}`` (SI floats);
        ``m_payload`` [kg]; ``p_s`` [Pa]; ``load``: the tip load, a
        :class:`~ehagym.scenario.loads.VectorLoad` as a dict (``to_dict``);
        ``feasibility_margin`` [Pa] (> 0 feasible), ``feasibility_margins`` (per actuator, Pa),
        ``feasible`` (bool).
    """
    cfg = config if config is not None else RandomizationConfig()
    d: dict[str, Any] = {}
    for joint in ("upper", "fore"):
        d[joint] = draw_theta(rng, cfg)
    d["m_payload"] = float(rng.uniform(*cfg.m_payload))
    d["p_s"] = float(rng.uniform(*cfg.p_s))
    d["load"] = _draw_load(rng, cfg).to_dict()
    return _with_margin(d, base, cfg.horizon, reference)


def draw_many(
    rng: np.random.Generator,
    n: int,
    config: RandomizationConfig | None = None,
    base: ArmPlantParams | None = None,
) -> list[dict[str, Any]]:
    """``n`` successive :func:`draw` results from ``rng``."""
    base = base if base is not None else load_arm_plant_params()
    return [draw(rng, config, base) for _ in range(n)]
