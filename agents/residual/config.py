"""Training configs of ``ehagym train`` (``configs/rl/*.yaml``): schema, validation, overrides.

A config has five sections; every unknown key raises :class:`ConfigError` listing the valid ones,
and every bad value one naming the field and its allowed range (the sections are pydantic models
on the package's settings config, :data:`ehagym.physics.params.CONFIG`).

* ``algo``: ``sac`` (default), ``td3`` or ``ppo``;
* ``env``: ``id`` and ``kwargs`` of :func:`gymnasium.make` (randomized ``ehagym/HydraulicArm-v0``);
* ``residual``: :class:`agents.residual.wrapper.ResidualSettings` (``base: null`` is pure RL);
* ``policy``: ``net_arch``, ``log_std_init`` and ``zero_init_mean`` (an untrained deterministic
  policy outputs exactly zero), ``action_noise`` (TD3: Gaussian sigma);
* ``algo_kwargs``: keyword arguments of the SB3 algorithm (checked against its signature by
  :mod:`agents.residual.train`);
* ``train``: the run (:class:`TrainSettings`).

No torch or SB3 import here.

>>> cfg = load_config(CONFIG_DIR / "residual_sac.yaml", ["train.total_timesteps=500"])
>>> cfg.algo, cfg.train.total_timesteps, cfg.residual.base
('sac', 500, 'blf_dsc')
>>> try:
...     load_config(CONFIG_DIR / "residual_sac.yaml", ["train.total_timestep=5"])
... except ConfigError as err:
...     print(str(err)[:80])
unknown key 'total_timestep' in --set section 'train'; valid keys are ['batched'
"""

from __future__ import annotations

import copy
import dataclasses
import os
from collections.abc import Sequence
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from ehagym.configs import ROOT as CONFIG_ROOT
from pydantic import Field, ValidationInfo, field_validator
from pydantic.dataclasses import dataclass

from agents.residual.wrapper import ResidualSettings
from ehagym.envs.registration import env_kwarg_names
from ehagym.evaluation.seeds import check_disjoint
from ehagym.physics.params import CONFIG, load_yaml, params_from_dict
from ehagym.spec import SpecError, parse_overrides, parse_value

__all__ = ["ALGOS", "CONFIG_DIR", "RL_MODULES", "ConfigError", "PolicySettings", "TrainConfig",
           "TrainSettings", "describe_error", "load_config", "require_rl", "seed_set"]

#: The shipped training configs (``configs/rl/`` in the repository).
CONFIG_DIR = CONFIG_ROOT / "rl"
ALGOS: tuple[str, ...] = ("sac", "td3", "ppo")
SECTIONS = ("algo", "env", "residual", "policy", "algo_kwargs", "train")


#: An invalid training config (unknown key, bad value, overlapping seeds): the package's one
#: settings error.
ConfigError = SpecError
#: Env of a config that names none.
DEFAULT_ENV_ID = "ehagym/HydraulicArm-v0"
#: The modules of the ``rl`` extra (``pip install 'ehagym[rl]'``).
RL_MODULES = ("torch", "stable_baselines3")


def require_rl(what: str) -> None:
    """Import the modules of the ``rl`` extra; an :class:`ImportError` names the extra and its install."""
    import importlib

    for name in RL_MODULES:
        try:
            importlib.import_module(name)
        except ImportError as err:
            raise ImportError(f"{what} needs the optional extra 'rl' ({err}): "
                              "pip install 'ehagym[rl]'") from err


def describe_error(err: BaseException) -> str:
    """``"Type: first line of the message"``, for one-line errors about a file that cannot be read."""
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0]}" if text else type(err).__name__


def seed_set(spec: Any, what: str) -> range | list[int]:
    """Seeds from ``[start, stop]`` given as ``{"range": [start, stop]}`` or an explicit list."""
    if isinstance(spec, dict):
        if set(spec) != {"range"} or len(spec["range"]) != 2:
            raise ConfigError(f"{what} must be a list of ints or {{range: [start, stop]}}, got {spec!r}")
        lo, hi = (int(v) for v in spec["range"])
        if not 0 <= lo < hi:
            raise ConfigError(f"{what}: range must satisfy 0 <= start < stop, got {spec['range']}")
        return range(lo, hi)
    if isinstance(spec, list | tuple) and spec and all(isinstance(s, int) and s >= 0 for s in spec):
        if len(set(spec)) != len(spec):
            raise ConfigError(f"{what}: seeds must be distinct")
        return [int(s) for s in spec]
    raise ConfigError(
        f"{what} must be a non-empty list of ints >= 0 or {{range: [start, stop]}}, got {spec!r}"
    )


#: An int setting >= 1 (a bool is not an int here).
_COUNT = {"strict": True, "ge": 1}


@dataclass(config=CONFIG)
class TrainSettings:
    """The run.

    Attributes
    ----------
    total_timesteps : int
        Policy decisions (wrapper steps, over all envs) to train for.
    n_envs : int
        Training envs, stepped together in one process (:func:`agents.residual.vec.make_vec_env`).
    batched : bool
        Step the training envs as one batch (one physics and one base-controller call per env step
        for all of them); False steps them one after the other (``DummyVecEnv``), the same
        transitions, slower.
    seed : int
        Seed of the run (model, env order, exploration): the same config gives the same run.
    train_seeds : dict or list
        Episode seeds of the training envs (``{range: [start, stop]}`` or a list).
    eval_seeds : dict or list
        Held-out episode seeds of ``EvalCallback``; must not overlap ``train_seeds``.
    eval_freq : int
        Evaluate every this many decisions (over all envs; divided by ``n_envs`` for SB3).
    eval_episodes : int
        Episodes per evaluation (the first ``eval_episodes`` of ``eval_seeds``).
    checkpoint_freq : int
        Save a checkpoint (model, VecNormalize, replay buffer) every this many decisions.
    normalize_obs, normalize_reward : bool
        ``VecNormalize`` settings.
    torch_threads : int
        ``torch.set_num_threads`` (1: leave the other cores to the simulation).
    out : str
        Output folder of the run (model, config, logs, checkpoints, curves).
    """

    total_timesteps: int = Field(50_000, **_COUNT, description="policy decisions to train for")
    n_envs: int = Field(4, **_COUNT, description="parallel training envs")
    batched: bool = Field(True, strict=True,
                          description="one batched VecEnv (make_vec_env), not a DummyVecEnv of single envs")
    seed: int = Field(0, strict=True, ge=0, description="seed of the run")
    train_seeds: Any = Field(default_factory=lambda: {"range": [100_000, 1_100_000]},
                             description="episode seeds of the training envs")
    eval_seeds: Any = Field(default_factory=lambda: {"range": [50_000, 50_010]},
                            description="held-out episode seeds of the evaluations")
    eval_freq: int = Field(5_000, **_COUNT, description="decisions between evaluations")
    eval_episodes: int = Field(5, **_COUNT, description="episodes per evaluation")
    checkpoint_freq: int = Field(10_000, **_COUNT, description="decisions between checkpoints")
    normalize_obs: bool = Field(True, strict=True, description="VecNormalize the observations")
    normalize_reward: bool = Field(False, strict=True, description="VecNormalize the reward")
    torch_threads: int = Field(1, **_COUNT, description="torch threads")
    out: str = Field("runs/residual_sac", description="output folder of the run")

    @field_validator("train_seeds")
    @classmethod
    def _train_seeds(cls, v: Any) -> Any:
        seed_set(v, "train.train_seeds")
        return v

    @field_validator("eval_seeds")
    @classmethod
    def _eval_seeds(cls, v: Any, info: ValidationInfo) -> Any:
        ev = seed_set(v, "train.eval_seeds")
        if "train_seeds" in info.data:
            check_disjoint(train_seeds=seed_set(info.data["train_seeds"], "train.train_seeds"), eval_seeds=ev)
        return v

    @field_validator("eval_episodes")
    @classmethod
    def _eval_episodes(cls, v: int, info: ValidationInfo) -> int:
        n = len(seed_set(info.data["eval_seeds"], "train.eval_seeds")) if "eval_seeds" in info.data else v
        if v > n:
            raise ValueError(f"must be at most the number of eval_seeds ({n})")
        return v

    @property
    def train_seed_set(self) -> range | list[int]:
        """The training seeds."""
        return seed_set(self.train_seeds, "train.train_seeds")

    @property
    def eval_seed_list(self) -> list[int]:
        """The held-out seeds used by ``EvalCallback``."""
        return list(seed_set(self.eval_seeds, "train.eval_seeds"))[: self.eval_episodes]


@dataclass(config=CONFIG)
class PolicySettings:
    """Network and exploration.

    Attributes
    ----------
    net_arch : tuple of int
        Hidden layers of the actor and the critic(s) (a non-empty list of ints >= 1).
    log_std_init : float
        Initial log standard deviation of the Gaussian (SAC, PPO): ``-2`` gives 0.14 of ``scale``.
    zero_init_mean : bool
        Zero the last layer of the actor's mean, so the untrained deterministic policy is ``a = 0``
        (the base controller exactly).
    action_noise : float
        TD3: standard deviation of the Gaussian exploration noise (in units of the action range).
    """

    net_arch: tuple[Annotated[int, Field(**_COUNT)], ...] = Field(
        (64, 64), min_length=1, description="hidden layer sizes")
    log_std_init: float = Field(-2.0, allow_inf_nan=False, description="initial log std of the Gaussian")
    zero_init_mean: bool = Field(True, strict=True, description="untrained policy outputs exactly zero")
    action_noise: float = Field(0.1, ge=0.0, allow_inf_nan=False, description="TD3 exploration noise")


@dataclass(config=CONFIG)
class TrainConfig:
    """A validated training config (see the module docstring)."""

    algo: Literal[ALGOS]
    env: dict[str, Any]
    residual: ResidualSettings
    policy: PolicySettings
    algo_kwargs: dict[str, Any]
    train: TrainSettings

    @field_validator("algo", mode="before")
    @classmethod
    def _algo(cls, v: Any) -> Any:
        return v.lower() if isinstance(v, str) else v

    @field_validator("env", mode="before")
    @classmethod
    def _env(cls, v: Any) -> Any:
        if v is None:
            v = {}
        if not isinstance(v, dict):
            return v  # the type check names it
        bad = sorted(set(v) - {"id", "kwargs"})
        if bad:
            raise ValueError(f"unknown key(s) {bad}; valid keys are ['id', 'kwargs']")
        return {"id": v.get("id", DEFAULT_ENV_ID), "kwargs": dict(v.get("kwargs") or {})}

    @field_validator("algo_kwargs", mode="before")
    @classmethod
    def _algo_kwargs(cls, v: Any) -> Any:
        return {} if v is None else v

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping (what ``config.yaml`` beside the model holds)."""
        return {
            "algo": self.algo,
            "env": copy.deepcopy(self.env),
            "residual": dataclasses.asdict(self.residual),
            "policy": {**dataclasses.asdict(self.policy), "net_arch": list(self.policy.net_arch)},
            "algo_kwargs": copy.deepcopy(self.algo_kwargs),
            "train": dataclasses.asdict(self.train),
        }

    def dump(self, path: str | Path) -> Path:
        """Write the resolved config as YAML."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False), encoding="utf-8")
        return path


def _fields(cls: type) -> list[str]:
    return sorted(f.name for f in dataclasses.fields(cls))


def _section(cls: type, data: Any, name: str) -> Any:
    """The settings ``cls`` of section ``name`` (errors name the field and its allowed range)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"section {name!r} must be a mapping, got {data!r}")
    return params_from_dict(cls, data, where=name)


def from_dict(data: dict[str, Any]) -> TrainConfig:
    """Validate a config mapping.

    Raises
    ------
    ConfigError
        On an unknown section or key (the valid ones are listed) or an invalid value.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"a training config must be a mapping, got {type(data).__name__}")
    bad = sorted(set(data) - set(SECTIONS))
    if bad:
        raise ConfigError(f"unknown section(s) {bad}; valid sections are {list(SECTIONS)}")
    return params_from_dict(TrainConfig, {
        "algo": data.get("algo", "sac"),
        "env": data.get("env"),
        "residual": _section(ResidualSettings, data.get("residual"), "residual"),
        "policy": _section(PolicySettings, data.get("policy"), "policy"),
        "algo_kwargs": data.get("algo_kwargs"),
        "train": _section(TrainSettings, data.get("train"), "train"),
    }, where="config")


def apply_sets(data: dict[str, Any], items: Sequence[str]) -> dict[str, Any]:
    """Apply ``section.key=value`` overrides (the one ``--set`` parser, :func:`ehagym.spec.parse_overrides`).

    ``env.kwargs.<name>`` keys are checked against the scenario spec of the config's env id.
    """
    env = data.get("env") or {}
    env_id = next((parse_value(i.split("=", 1)[1]) for i in items if i.startswith("env.id=")),
                  env.get("id", DEFAULT_ENV_ID))
    try:
        env_keys = env_kwarg_names(str(env_id))
    except ValueError:
        env_keys = None  # an unknown id is reported when the config is validated
    sections: dict[str, Any] = {
        "env": {"id": None, "kwargs": env_keys},
        "residual": _fields(ResidualSettings),
        "policy": _fields(PolicySettings),
        "algo_kwargs": None,
        "train": _fields(TrainSettings),
    }
    return parse_overrides(items, sections, bare=("algo",), into=data)


def load_config(path: str | Path | Traversable, sets: Sequence[str] = ()) -> TrainConfig:
    """Read a YAML training config (a path or a shipped config), apply ``--set`` overrides, validate it."""
    path = Path(path) if isinstance(path, str | os.PathLike) else path
    if not path.is_file():
        raise FileNotFoundError(f"training config {str(path)!r} does not exist")
    return from_dict(apply_sets(load_yaml(path), sets))
