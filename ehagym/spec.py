r"""Scenario specs: every setting of the environments, declared once, and the ``--set`` override parser.

A scenario spec (:class:`EHASpec` for ``ehagym/EHA-v0``, :class:`ArmSpec` for
``ehagym/HydraulicArm-v0``; both :class:`ScenarioSpec`) is a frozen pydantic model with eight
sections:

========================  ========================================================================
``plant``                 nominal plant (``params`` / ``plant``), ``randomize``, ``randomization``
                          (arm), the starting state ``start``
``reference``             a reference preset name, a reference dict, or one dict per actuator
``load``                  the external load ``F_L(t)`` (EHA, argument ``load``) or the tip force
                          (arm, argument ``tip_load``); ``None``: the default
``sensors``               :class:`~ehagym.scenario.sensors.SensorConfig` (or a preset name)
``effects``               :class:`~ehagym.scenario.effects.EffectsConfig` (or a preset name): the
                          bench effects the paper leaves out, all off by default
``reward``                the weights (argument ``reward_weights``), ``k_c1``, ``x3bar_margin``
``integration``           ``control_period``, ``substep``, ``backend``, ``integrator``, ``threads``
``termination``           ``episode_length``, ``end_stop_tolerance``, ``impact_speed``,
                          ``cavitation_pressure``, ``terminate_on``
========================  ========================================================================

Each field's flat name is the environment keyword argument (:meth:`ScenarioSpec.kwarg_paths`):
``gym.make("ehagym/EHA-v0", spec=s, episode_length=2.0)`` takes the spec ``s`` with that one
override. A spec is plain data: :meth:`ScenarioSpec.to_yaml` / :func:`load_spec` round-trip it.
Every bad value raises :class:`SpecError` naming the field (dotted path and argument) and the
allowed range or choices.

:func:`parse_overrides` is the one parser of ``key=value`` overrides (``--set`` of ``ehagym
evaluate``, ``reproduce``, ``tune`` and ``train``).

Examples
--------
>>> s = EHASpec.from_kwargs(episode_length=2.0, sensors="encoder8bit")
>>> s.termination.episode_length, s.sensors.encoder, s.max_steps
(2.0, True, 2000)
>>> EHASpec.from_yaml_text(s.to_yaml()) == s
True
>>> try:
...     EHASpec.from_kwargs(control_period=-1.0)
... except SpecError as err:
...     print(str(err).splitlines()[1].replace("): ", "):\n  "))
  integration.control_period (argument control_period):
  Input should be greater than 0; got -1.0 (allowed: gt 0.0)
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic.dataclasses import dataclass

from ehagym.physics.coupled import ArmPlantParams
from ehagym.physics.integrate import BACKENDS, INTEGRATORS, default_n_sub
from ehagym.physics.params import CONFIG, EHAParams, SpecError
from ehagym.scenario import effects as effects_mod
from ehagym.scenario import loads as loads_mod
from ehagym.scenario import randomization as rz
from ehagym.scenario import references as refs_mod
from ehagym.scenario import sensors as sensors_mod

__all__ = [
    "ArmPlantSpec",
    "ArmSpec",
    "EHAPlantSpec",
    "EHASpec",
    "IntegrationSpec",
    "RewardSpec",
    "RewardWeights",
    "START_MODES",
    "ScenarioSpec",
    "SpecError",
    "TERMINATION_REASONS",
    "TerminationSpec",
    "load_spec",
    "parse_overrides",
    "parse_value",
    "spec_class",
]

#: Accepted values of ``start`` (the initial state).
START_MODES = ("reference", "rest")
#: Conditions that can end an episode (``terminate_on``); all of them by default.
TERMINATION_REASONS = ("end_stop", "cavitation", "non_finite")

_POS = {"gt": 0.0, "allow_inf_nan": False}
_NONNEG = {"ge": 0.0, "allow_inf_nan": False}


def _plain(v: Any) -> Any:
    """Plain YAML-able data: tuples become lists, numpy scalars Python numbers (recursively)."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


# ---- sections ---------------------------------------------------------------------------------------


@dataclass(config=CONFIG)
class RewardWeights:
    """Weights of the reward terms (see the env docstrings).

    Attributes
    ----------
    tracking : float
        Weight of the tracking term ``-mean_i min(|e_i| / error_scale, 1)`` [-].
    error_scale : float
        Tracking error at which the tracking term saturates [m] (default 10 mm).
    action : float
        Weight of the action term ``-mean_i a_i^2`` [-].
    smoothness : float
        Weight of the smoothness term ``-mean_i ((a_i - a_prev_i) / 2)^2`` [-].
    constraint : float
        Weight of the constraint term ``-(share of violated constraints)`` [-].
    """

    tracking: Annotated[float, Field(**_NONNEG, description="tracking weight [-]")] = 1.0
    error_scale: Annotated[float, Field(**_POS, description="tracking error scale [m]")] = 0.01
    action: Annotated[float, Field(**_NONNEG, description="action weight [-]")] = 0.05
    smoothness: Annotated[float, Field(**_NONNEG, description="smoothness weight [-]")] = 0.05
    constraint: Annotated[float, Field(**_NONNEG, description="constraint weight [-]")] = 0.1

    @property
    def step_bound(self) -> float:
        """Largest magnitude of the per-step reward without the termination term [-]."""
        return self.tracking + self.action + self.smoothness + self.constraint


class _Section(BaseModel):
    """Base of the spec models (the package's settings config).

    Build specs with :meth:`ScenarioSpec.from_kwargs` / :meth:`ScenarioSpec.from_dict`, which raise
    :class:`SpecError`; calling a class directly raises pydantic's ``ValidationError`` (also a
    :class:`ValueError`).
    """

    model_config = CONFIG


class IntegrationSpec(_Section):
    """How the plant is advanced over a control period."""

    control_period: float = Field(1e-3, **_POS, description="control period [s]")
    substep: float | None = Field(None, **_POS, description="largest RK4 sub-step [s] (None: 20 us)")
    backend: Literal[BACKENDS] = Field("numba", description="physics path: the compiled kernels")
    integrator: Literal[INTEGRATORS] = Field("adaptive", description="adaptive (error-controlled) or rk4")
    threads: int | None = Field(
        None, ge=1, le=4096,
        description="threads of a vector env's parallel step (None: numba's process setting, all cores)",
    )

    @field_validator("backend", mode="before")
    @classmethod
    def _backend(cls, v: Any) -> Any:
        return "numba" if v == "auto" else v

    @property
    def n_sub(self) -> int:
        """RK4 sub-steps per control period."""
        return default_n_sub(self.control_period, self.substep)


class TerminationSpec(_Section):
    """When an episode ends."""

    episode_length: float = Field(10.0, **_POS, description="episode length, the time limit [s]")
    end_stop_tolerance: float = Field(1e-4, **_POS, description="end-stop penetration that ends [m]")
    impact_speed: float = Field(0.05, **_POS, description="end-stop impact speed that ends [m/s]")
    cavitation_pressure: float = Field(
        -0.5e5, allow_inf_nan=False, description="chamber pressure (gauge) that ends [Pa]"
    )
    terminate_on: tuple[Literal[TERMINATION_REASONS], ...] = Field(
        TERMINATION_REASONS, description="conditions that end the episode (a subset, [] for none)"
    )

    @field_validator("terminate_on", mode="before")
    @classmethod
    def _names(cls, v: Any) -> Any:
        if v is None:
            return TERMINATION_REASONS
        if isinstance(v, str):
            return (v,)
        if isinstance(v, set | frozenset):
            return tuple(sorted(v, key=str))
        return v

    @field_validator("terminate_on", mode="after")
    @classmethod
    def _order(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(r for r in TERMINATION_REASONS if r in v)


class RewardSpec(_Section):
    """The reward and the constraint values it counts."""

    weights: RewardWeights = Field(
        default_factory=RewardWeights,
        description="reward weights",
        json_schema_extra={"kwarg": "reward_weights"},
    )
    k_c1: float = Field(1e-3, **_POS, description="position-error barrier [m]")
    x3bar_margin: float = Field(1e5, ge=0.0, allow_inf_nan=False, description="margin inside Remark 4 [Pa]")

    @field_validator("weights", mode="before")
    @classmethod
    def _weights(cls, v: Any) -> Any:
        return RewardWeights() if v is None else v


class _PlantSpec(_Section):
    """Fields common to both plants: randomization switch and starting state."""

    randomize: bool | str = Field(False, description="draw the plant and load per episode (or a preset name)")
    start: Literal[START_MODES] = Field("reference", description="initial state: reference or rest")

    @field_validator("randomize", mode="before")
    @classmethod
    def _randomize(cls, v: Any) -> Any:
        rz.resolve_randomize(v)
        return bool(v) if not isinstance(v, str) else v


class EHAPlantSpec(_PlantSpec):
    """The single EHA's plant: nominal parameters, randomization, starting state."""

    params: EHAParams = Field(default_factory=EHAParams, description="nominal plant (Table I)")

    @field_validator("params", mode="before")
    @classmethod
    def _params(cls, v: Any) -> Any:
        return EHAParams() if v is None else v

    @field_validator("randomize", mode="after")
    @classmethod
    def _theta_preset(cls, v: Any) -> Any:
        """The single EHA draws theta over the paper's bounds: a preset with other ranges is refused."""
        if isinstance(v, str):
            ranges = rz.preset(v)
            off = {k: getattr(ranges, k) for k, b in rz.PAPER_THETA_BOUNDS.items() if getattr(ranges, k) != b}
            if off:
                raise ValueError(
                    f"EHA-v0 draws theta over the paper's bounds {rz.PAPER_THETA_BOUNDS} (randomize=True or "
                    f"'paper_bounds'); the preset {v!r} sets {off}, which it cannot honour"
                )
        return v


class ArmPlantSpec(_PlantSpec):
    """The arm's plant: nominal parameters, randomization ranges, starting state."""

    params: ArmPlantParams | None = Field(
        None, description="nominal plant (None: configs/paper.yaml)", json_schema_extra={"kwarg": "plant"}
    )
    randomization: str | dict[str, Any] | None = Field(None, description="ranges of the draws")

    @field_validator("randomization", mode="before")
    @classmethod
    def _ranges(cls, v: Any) -> Any:
        if isinstance(v, rz.RandomizationConfig):
            return _plain(dataclasses.asdict(v))
        if isinstance(v, dict):
            return _plain(v)
        return v


class ScenarioSpec(_Section):
    """Settings of one environment (see the module docstring); subclassed per env."""

    #: Registered id of the environment (``ehagym/...``).
    env_id: ClassVar[str] = ""
    n_actuators: ClassVar[int] = 1

    plant: Any = None
    reference: str | dict[str, Any] | list[dict[str, Any]] = Field(
        "paper", description="reference preset name, reference dict, or one dict per actuator"
    )
    load: dict[str, Any] | None = None
    sensors: sensors_mod.SensorConfig = Field(
        default_factory=sensors_mod.SensorConfig, description="sensor models (or a preset name)"
    )
    effects: effects_mod.EffectsConfig = Field(
        default_factory=effects_mod.EffectsConfig, description="bench effects (or a preset name)"
    )
    reward: RewardSpec = Field(default_factory=RewardSpec)
    integration: IntegrationSpec = Field(default_factory=IntegrationSpec)
    termination: TerminationSpec = Field(default_factory=TerminationSpec)

    @field_validator("reference", mode="before")
    @classmethod
    def _reference(cls, v: Any) -> Any:
        if v is None:
            return "paper"
        if isinstance(v, str):
            if v not in refs_mod.PRESETS:
                raise ValueError(
                    f"unknown reference preset {v!r}; valid presets are {list(refs_mod.PRESETS)}"
                )
            return v
        if isinstance(v, refs_mod.Reference | dict):
            return _plain(refs_mod.reference_from_dict(v).to_dict())
        if isinstance(v, list | tuple):
            if len(v) != cls.n_actuators:
                raise ValueError(f"need one reference per actuator ({cls.n_actuators}), got {len(v)}")
            return [_plain(refs_mod.reference_from_dict(r).to_dict()) for r in v]
        raise ValueError(
            f"reference must be a preset name {list(refs_mod.PRESETS)}, a Reference, a dict or a list "
            f"of them, got {type(v).__name__}"
        )

    @field_validator("sensors", "effects", mode="before")
    @classmethod
    def _preset(cls, v: Any, info: ValidationInfo) -> Any:
        """A preset name (or ``None``) of the sensors or the effects becomes its config."""
        if v is None or isinstance(v, str):
            build = sensors_mod.sensor_config if info.field_name == "sensors" else effects_mod.effects_config
            return build(v)
        return v

    @model_validator(mode="after")
    def _cross(self) -> ScenarioSpec:
        t, c = self.termination.episode_length, self.integration.control_period
        if t < c:
            raise ValueError(
                f"termination.episode_length ({t} s) must be at least one integration.control_period ({c} s)"
            )
        return self

    # ---- derived ----------------------------------------------------------------------------------
    @property
    def max_steps(self) -> int:
        """Control steps per episode (``round(episode_length / control_period)``)."""
        return max(1, int(round(self.termination.episode_length / self.integration.control_period)))

    # ---- flat keyword arguments -----------------------------------------------------------------
    @classmethod
    @functools.cache
    def kwarg_paths(cls) -> dict[str, tuple[str, ...]]:
        """Env keyword argument -> field path (``{"episode_length": ("termination", "episode_length")}``)."""
        out: dict[str, tuple[str, ...]] = {}
        for name, info in cls.model_fields.items():
            sub = info.annotation
            if isinstance(sub, type) and issubclass(sub, _Section):
                for leaf, linfo in sub.model_fields.items():
                    out[_kwarg(leaf, linfo)] = (name, leaf)
            else:
                out[_kwarg(name, info)] = (name,)
        return out

    @classmethod
    def coerce(cls, spec: Any) -> ScenarioSpec:
        """``spec`` as an instance: ``None`` (defaults), an instance, or a mapping (``to_dict`` output)."""
        if spec is None:
            return cls()
        if isinstance(spec, cls):
            return spec
        if isinstance(spec, Mapping):
            return cls.from_dict(spec)
        raise SpecError(f"spec must be None, a {cls.__name__} or a mapping, got {type(spec).__name__}")

    @classmethod
    def from_kwargs(cls, spec: Any = None, **kwargs: Any) -> ScenarioSpec:
        """The spec ``spec`` (default: the defaults) with env keyword arguments as overrides.

        Raises
        ------
        SpecError
            On an unknown argument (the valid ones are listed) or a bad value.
        """
        paths = cls.kwarg_paths()
        unknown = sorted(set(kwargs) - set(paths))
        if unknown:
            raise SpecError(
                f"{cls.env_id}: unknown argument(s) {unknown}; valid ones are {sorted(paths) + ['spec']}"
            )
        base = cls.coerce(spec)
        if not kwargs:
            return base
        data: dict[str, Any] = {k: getattr(base, k) for k in cls.model_fields}
        for name, value in kwargs.items():
            path = paths[name]
            if len(path) == 1:
                data[path[0]] = value
            else:
                sec = data[path[0]]
                data[path[0]] = sec = dict(sec) if isinstance(sec, BaseModel) else sec
                sec[path[1]] = value
        return cls._validated(data)

    @classmethod
    def _validated(cls, data: Any) -> ScenarioSpec:
        try:
            return cls.model_validate(data)
        except ValidationError as err:
            raise SpecError(_format_error(cls, err)) from None

    # ---- plain data and YAML ------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain data (``env`` plus the sections); :meth:`from_dict` rebuilds an equal spec."""
        return {"env": self.env_id, **_plain(self.model_dump(mode="json"))}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ScenarioSpec:
        """Validate plain data (an ``env`` key, if present, must name this spec's env)."""
        data = dict(data)
        env = data.pop("env", cls.env_id)
        if env != cls.env_id:
            raise SpecError(f"env: this is a {cls.env_id} spec, got {env!r}")
        return cls._validated(data)

    def to_yaml(self, path: str | Path | None = None) -> str:
        """YAML text of :meth:`to_dict` (also written to ``path`` if given)."""
        text = yaml.safe_dump(self.to_dict(), sort_keys=False)
        if path is not None:
            Path(path).write_text(text, encoding="utf-8")
        return text

    @classmethod
    def from_yaml_text(cls, text: str) -> ScenarioSpec:
        """Validate YAML text (a mapping of sections)."""
        data = yaml.safe_load(text) or {}
        if not isinstance(data, dict):
            raise SpecError(f"a scenario spec must be a mapping, got {type(data).__name__}")
        return cls.from_dict(data)


def _kwarg(name: str, info: Any) -> str:
    extra = info.json_schema_extra
    return extra.get("kwarg", name) if isinstance(extra, dict) else name


class EHASpec(ScenarioSpec):
    """Settings of ``ehagym/EHA-v0`` (arguments of :class:`ehagym.envs.eha_env.EHAEnv`)."""

    env_id: ClassVar[str] = "ehagym/EHA-v0"
    n_actuators: ClassVar[int] = 1

    plant: EHAPlantSpec = Field(default_factory=EHAPlantSpec)
    load: dict[str, Any] | None = Field(
        None, description="F_L(t) spec dict (None: 300 + 100 sin(2 pi t) N, or a random load if randomized)"
    )

    @field_validator("load", mode="before")
    @classmethod
    def _load(cls, v: Any) -> Any:
        if v is None:
            return None
        load = loads_mod.load_from_dict(v)
        if load.dim != 1:
            raise ValueError("EHA-v0: the load must be a scalar force spec")
        return _plain(load.to_dict())

    @field_validator("effects", mode="after")
    @classmethod
    def _stages_only(cls, v: effects_mod.EffectsConfig) -> effects_mod.EffectsConfig:
        """The single EHA models the step's effects only: a plant effect is refused, not ignored."""
        if v.plant_on:
            raise ValueError(
                "EHA-v0 models the valve command's dead band, hysteresis and delay and the sensors' "
                "delay; seal friction, second-order spools and a finite supply are modelled for "
                "ehagym/HydraulicArm-v0 only"
            )
        return v


class ArmSpec(ScenarioSpec):
    """Settings of ``ehagym/HydraulicArm-v0`` (arguments of :class:`ehagym.envs.arm_env.HydraulicArmEnv`)."""

    env_id: ClassVar[str] = "ehagym/HydraulicArm-v0"
    n_actuators: ClassVar[int] = 2

    plant: ArmPlantSpec = Field(default_factory=ArmPlantSpec)
    load: dict[str, Any] | None = Field(
        None,
        description="tip force: a two-component VectorLoad dict (None: none, or the drawn one if randomized)",
        json_schema_extra={"kwarg": "tip_load"},
    )

    @field_validator("load", mode="before")
    @classmethod
    def _load(cls, v: Any) -> Any:
        out = loads_mod.tip_load(v)
        return None if out is None else _plain(out.to_dict())

    _ranges: rz.RandomizationConfig = PrivateAttr()

    @model_validator(mode="after")
    def _resolve_ranges(self) -> ArmSpec:
        _, preset = rz.resolve_randomize(self.plant.randomize)
        try:
            self._ranges = rz.resolve_randomization(
                self.plant.randomization, self.termination.episode_length, preset)
        except ValueError as err:
            raise ValueError(f"plant.randomization: {err}") from None
        return self

    @property
    def ranges(self) -> rz.RandomizationConfig:
        """The draw ranges: ``plant.randomization`` resolved (its preset, ``horizon = episode_length``)."""
        return self._ranges


#: Spec class of each registered id.
SPECS: dict[str, type[ScenarioSpec]] = {c.env_id: c for c in (EHASpec, ArmSpec)}


def spec_class(env_id: str) -> type[ScenarioSpec]:
    """The spec class of a registered id (``ehagym/EHA-v0`` or ``ehagym/HydraulicArm-v0``)."""
    try:
        return SPECS[env_id]
    except KeyError:
        raise SpecError(f"no scenario spec for env id {env_id!r}; valid ids are {sorted(SPECS)}") from None


def load_spec(path: str | Path) -> ScenarioSpec:
    """Read a scenario spec from a YAML file; its ``env`` key picks the spec class."""
    data = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    if not isinstance(data, dict) or "env" not in data:
        raise SpecError(f"{path}: a scenario spec needs a mapping with an 'env' key, one of {sorted(SPECS)}")
    return spec_class(data["env"]).from_dict(data)


def _format_error(cls: type, err: ValidationError) -> str:
    """One line per error: the dotted field path, the env argument it comes from, the allowed range."""
    paths = cls.kwarg_paths() if issubclass(cls, ScenarioSpec) else {}
    back = {p: k for k, p in paths.items()}
    title = cls.env_id if issubclass(cls, ScenarioSpec) else cls.__name__
    lines = [f"invalid {title} spec:"]
    for e in err.errors():
        loc = tuple(str(p) for p in e["loc"])
        arg = next((back[loc[:n]] for n in (2, 1) if loc[:n] in back), None)
        where = ".".join(loc) or "(spec)"
        if arg is not None and arg != where:
            where += f" (argument {arg})"
        msg = e["msg"].removeprefix("Value error, ")
        ctx = {k: v for k, v in (e.get("ctx") or {}).items() if k not in ("error", "expected")}
        rng = " (allowed: " + ", ".join(f"{k} {v}" for k, v in ctx.items()) + ")" if ctx else ""
        got = f"; got {e['input']!r}" if e["type"] != "value_error" and "input" in e else ""
        lines.append(f"  {where}: {msg}{got}{rng}")
    return "\n".join(lines)


# ---- the override parser ------------------------------------------------------------------------


def parse_value(text: str) -> Any:
    """Parse an override value: int, float, then YAML, else the text itself.

    Examples
    --------
    >>> [parse_value(s) for s in ("3", "1e-3", "true", "[1, 2]", "ideal")]
    [3, 0.001, True, [1, 2], 'ideal']
    """
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def parse_overrides(
    items: Sequence[str],
    sections: Mapping[str, Sequence[str] | None],
    *,
    bare: Sequence[str] = (),
    into: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Parse ``section.key=value`` overrides (``--set`` of every command) into a nested mapping.

    Parameters
    ----------
    items : sequence of str
        ``section.key[.deeper]=value`` strings; values go through :func:`parse_value`.
    sections : mapping
        Valid section -> its valid keys: ``None`` (any key, checked by its consumer), a sequence of
        keys, or a mapping key -> the valid keys one level deeper (the same forms).
    bare : sequence of str
        Keys accepted without a section (``algo`` of a training config).
    into : mapping, optional
        Data to apply the overrides to (deep-copied; default empty).

    Returns
    -------
    dict
        ``{section: {key: value or nested mapping}}`` (plus the bare keys), merged into ``into``.

    Raises
    ------
    SpecError
        On a malformed item, an unknown section or key (the valid ones are listed), or a key set
        both as a value and as a mapping.
    """
    out: dict[str, Any] = copy.deepcopy(dict(into or {}))
    names = list(sections)
    for item in items:
        if "=" not in item:
            raise SpecError(f"--set expects key=value, got {item!r}")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        value = parse_value(text)
        if len(parts) == 1 and parts[0] in bare:
            out[parts[0]] = value
            continue
        if len(parts) < 2 or not all(parts):
            raise SpecError(f"--set key {key!r} must be section.key with section one of {names}")
        section, rest = parts[0], parts[1:]
        if section not in sections:
            raise SpecError(f"unknown --set section {section!r} in {item!r}; valid sections are {names}")
        valid, where = sections[section], section
        for k in rest:
            if valid is None:
                break
            if k not in valid:
                raise SpecError(
                    f"unknown key {k!r} in --set section {where!r}; valid keys are {sorted(valid)}"
                )
            valid = valid[k] if isinstance(valid, Mapping) else None
            where += "." + k
        d = out
        for i, k in enumerate(parts[:-1]):
            nxt = d.get(k)
            if nxt is None:
                nxt = d[k] = {}
            if not isinstance(nxt, dict):
                head = ".".join(parts[: i + 1])
                raise SpecError(f"cannot set {key}: {head!r} is already a value ({nxt!r})")
            d = nxt
        d[parts[-1]] = value
    return out
