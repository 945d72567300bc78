"""Residual RL on top of an analytic controller: ``u = clip(u_base + scale * a, -1, 1)``.

:class:`ResidualWrapper` is a Gymnasium wrapper of one env: one wrapper step is one residual
decision, held for ``n_hold`` env steps. Its mechanics (timing, reward, observation, ``info``, the
safe residual) are :class:`agents.residual.core.ResidualCore`'s with one row, described in
:mod:`agents.residual.core`. The module also holds the residual settings (:class:`ResidualSettings`)
and the episode seed schedule (:class:`SeedSchedule`).

This module needs only numpy, gymnasium and :mod:`agents` (no torch, no SB3), so the wrapped env can
be built, checked and stepped without the ``rl`` extra.

>>> import gymnasium as gym
>>> import ehagym
>>> env = ResidualWrapper(gym.make("ehagym/HydraulicArm-v0", episode_length=0.1), base="pi")
>>> obs, info = env.reset(seed=0)
>>> obs.shape, env.n_hold
((22,), 10)
>>> _, r, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
>>> bool(np.array_equal(info["u_applied"], info["u_base"]))
True
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pydantic import Field, ValidationInfo, field_validator
from pydantic.dataclasses import dataclass

from agents.residual.core import ResidualCore, n_features
from ehagym.physics.params import CONFIG, params_from_dict

__all__ = ["ResidualSettings", "ResidualWrapper", "SeedSchedule", "resolve_base_config"]

_POS = {"gt": 0.0, "allow_inf_nan": False}
_NONNEG = {"ge": 0.0, "allow_inf_nan": False}


@dataclass(config=CONFIG)
class ResidualSettings:
    """How the residual is applied and rewarded (the ``residual:`` section of a training config).

    Attributes
    ----------
    base : str or None
        Base controller name of :func:`agents.make_controller` (``None``: pure RL, ``u = scale * a``).
    base_config : dict or str or None
        The base controller's config: a mapping of overrides, or a YAML file, named relative to the
        shipped configs (:data:`ehagym.configs.ROOT`, e.g. ``controllers/tuned/bench/blf_dsc.yaml``)
        or by a filesystem path; a file's ``controller:`` key must name ``base``
        (:func:`resolve_base_config`).
    scale : float
        Residual authority, as a fraction of the valve range (``0.02`` = 0.2 V of 10 V), in ``(0, 2]``.
    policy_period : float
        Time between residual updates [s] (held in between); a multiple of the env's ``dt``.
    include_pressures : bool
        Add the chamber pressures to the observation.
    error_scale : float
        Tracking error normalizing the reward [m].
    error_clip : float
        Saturation of ``|e| / error_scale`` in the reward.
    residual_weight : float
        Weight of ``a^2``.
    rate_weight : float
        Weight of ``((a - a_prev) / 2)^2``.
    tv_weight : float
        Weight of the applied command's total variation over the hold [1/(V/s)] (module docstring);
        0 leaves the reward without a chatter term.
    """

    base: str | None = Field("blf_dsc", description="base controller (None: pure RL)")
    base_config: dict[str, Any] | str | None = Field(
        None, description="the base controller's config: overrides, or a shipped or filesystem YAML")
    scale: float = Field(0.02, **_POS, le=2.0, description="residual authority [share of the valve range]")
    policy_period: float = Field(0.01, **_POS, description="time between residual updates [s]")
    include_pressures: bool = Field(True, strict=True, description="chamber pressures in the observation")
    error_scale: float = Field(1e-3, **_POS, description="tracking error normalizing the reward [m]")
    error_clip: float = Field(10.0, **_POS, description="saturation of |e| / error_scale [-]")
    residual_weight: float = Field(0.01, **_NONNEG, description="weight of a^2 [-]")
    rate_weight: float = Field(0.01, **_NONNEG, description="weight of ((a - a_prev) / 2)^2 [-]")
    tv_weight: float = Field(0.0, **_NONNEG, description="weight of the applied command's TV [1/(V/s)]")

    @field_validator("base_config")
    @classmethod
    def _base_config(cls, v: Any, info: ValidationInfo) -> Any:
        if isinstance(v, str):
            resolve_base_config(v, info.data.get("base"))
        return v

    def base_config_mapping(self) -> dict[str, Any] | None:
        """The base controller's config as a mapping (a file's content; ``None``: the default)."""
        if isinstance(self.base_config, str):
            return resolve_base_config(self.base_config, self.base)[1]
        return None if self.base_config is None else dict(self.base_config)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> ResidualSettings:
        """Build from a mapping (errors: :class:`ehagym.spec.SpecError` naming the field and its range)."""
        return params_from_dict(cls, dict(d or {}), where="residual")


def resolve_base_config(name: str, base: str | None) -> tuple[Any, dict[str, Any]]:
    """The file and content of a ``residual.base_config`` given as a string.

    ``name`` is a config shipped with the package, relative to :data:`ehagym.configs.ROOT`
    (``controllers/tuned/bench/pi.yaml``; found after a non-editable install from any folder), or
    else a filesystem path. The file's ``controller:`` key must equal ``base``.

    Returns
    -------
    (file, mapping)
        The file (a path or an importlib resource) and its content without ``controller``.

    Raises
    ------
    ehagym.spec.SpecError
        If the file is found neither among the shipped configs nor on disk, is not a mapping, or
        its ``controller:`` key is missing or names another controller than ``base``.
    """
    import yaml
    from ehagym.configs import ROOT

    from agents.base import resolve_config_file
    from ehagym.spec import SpecError

    if base is None:
        raise SpecError(f"residual.base_config={name!r}: a config file needs a base controller "
                        "(residual.base is None)")
    try:
        res = resolve_config_file(name)
    except FileNotFoundError:
        raise SpecError(f"residual.base_config={name!r} is neither a config shipped with ehagym (relative to "
                        f"{ROOT}, e.g. 'controllers/tuned/bench/{base}.yaml') nor an existing file") from None
    data = yaml.safe_load(res.read_text(encoding="utf-8"))
    if not isinstance(data, dict):
        raise SpecError(f"residual.base_config={name!r}: the file must hold a mapping, got "
                        f"{type(data).__name__}")
    data = dict(data)
    ctrl = data.pop("controller", None)
    if ctrl != base:
        raise SpecError(f"residual.base_config={name!r} is a config of controller {ctrl!r}, but "
                        f"residual.base is {base!r}; the file's 'controller:' key must name the base "
                        "controller")
    return res, data


class SeedSchedule:
    """Episode seeds drawn from a fixed set (the training or the held-out seeds).

    Parameters
    ----------
    seeds : sequence of int or range
        The allowed seeds.
    seed : int
        Seed of the random order (``cycle=False``).
    cycle : bool
        Go through ``seeds`` in order, over and over (evaluation), instead of drawing at random.
    """

    def __init__(self, seeds: Sequence[int] | range, seed: int = 0, cycle: bool = False) -> None:
        self.seeds = seeds if isinstance(seeds, range) else [int(s) for s in seeds]
        if len(self.seeds) == 0:
            raise ValueError("a seed schedule needs at least one seed")
        self.cycle = cycle
        self.reseed(seed)

    def reseed(self, seed: int) -> None:
        """Restart the order from ``seed`` (cycle: from the first seed)."""
        self._rng = np.random.default_rng(seed)
        self._i = 0

    def next(self) -> int:
        """The next episode seed."""
        if self.cycle:
            s = self.seeds[self._i % len(self.seeds)]
            self._i += 1
            return int(s)
        return int(self.seeds[int(self._rng.integers(0, len(self.seeds)))])

    def episode_seed(self, seed: int | None) -> int:
        """The seed of the next episode for a ``reset(seed=seed)``: ``seed`` restarts the order first."""
        if seed is not None:
            self.reseed(seed)
        return self.next()


class ResidualWrapper(gym.Wrapper):
    """Residual action on top of an analytic controller, held over ``n_hold`` env steps.

    Parameters
    ----------
    env : gymnasium.Env
        An ehagym env (``ehagym/HydraulicArm-v0`` or ``ehagym/EHA-v0``).
    settings : ResidualSettings or dict, optional
        Residual settings; keyword arguments override its fields (``base="pi"``, ``scale=0.05``).
    seeds : sequence of int or range, optional
        If given, every ``reset()`` draws the episode's seed from this set (:class:`SeedSchedule`),
        so the wrapper only ever sees these plants; ``reset(seed=s)`` then re-seeds the *order* of
        the draws with ``s`` (what ``VecEnv.seed`` does) instead of using ``s`` as the episode seed.
    schedule_seed : int
        Seed of the order in which ``seeds`` are drawn.
    cycle : bool
        Draw ``seeds`` in order, cyclically (evaluation) rather than at random.
    **overrides
        Fields of :class:`ResidualSettings`.

    Notes
    -----
    Action: ``Box(-1, 1, (n_actuators,), float32)``, the residual in units of ``scale``.
    Observation: ``Box(-inf, inf, (n_features,), float32)`` (:mod:`agents.residual.core`); the raw
    features are O(1) for normal tracking and are normalized by ``VecNormalize`` in training.
    """

    def __init__(
        self,
        env: gym.Env,
        settings: ResidualSettings | dict[str, Any] | None = None,
        seeds: Sequence[int] | range | None = None,
        schedule_seed: int = 0,
        cycle: bool = False,
        **overrides: Any,
    ) -> None:
        super().__init__(env)
        if settings is None or isinstance(settings, dict):
            settings = ResidualSettings.from_dict({**(settings or {}), **overrides})
        elif overrides:
            settings = ResidualSettings.from_dict({**dataclasses.asdict(settings), **overrides})
        self.settings = settings
        self.core = ResidualCore(env, settings)
        self.n_hold = self.core.n_hold
        n = self.core.n_actuators
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        dim = n_features(n, settings.include_pressures)
        self.observation_space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.schedule = SeedSchedule(seeds, schedule_seed, cycle) if seeds is not None else None
        self._started = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset the env (a scheduled seed if ``seeds`` was given) and the base controller."""
        if self.schedule is not None and not (options and "episode" in options):
            seed = self.schedule.episode_seed(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        features = self.core.start(obs[None], _ROW)
        self._started = True
        info = dict(info)
        info["u_base"] = self.core.u_base[0].copy()
        return features[0], info

    def _step(self, u: NDArray[np.float32]) -> tuple[NDArray, NDArray, NDArray[np.bool_], NDArray[np.bool_],
                                                     dict[str, Any]]:
        """One env step as a row of the core (:meth:`agents.residual.core.ResidualCore.hold`)."""
        obs, _, terminated, truncated, info = self.env.step(u[0])
        e = np.asarray(info["e"], dtype=float).reshape(1, -1)
        return obs[None], e, np.array([terminated]), np.array([truncated]), info

    def step(self, action: NDArray) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Hold the residual ``action`` for ``n_hold`` env steps; return the mean reward."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"residual action must have shape {self.action_space.shape}, got {action!r}")
        hold = self.core.hold(a[None], self._step, _own_info)
        return (hold.features[0], float(hold.rewards[0]), bool(hold.terminated[0]), bool(hold.truncated[0]),
                hold.infos[0])


#: The wrapper's one row of the core.
_ROW = np.zeros(1, np.int64)


def _own_info(info: dict[str, Any], idx: NDArray[np.intp]) -> list[dict[str, Any]]:
    """The single env's info as the info of the core's one row."""
    return [dict(info)]
