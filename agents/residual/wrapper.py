"""Residual RL on top of an analytic controller: ``u = clip(u_base + scale * a, -1, 1)``.

This module needs only numpy, gymnasium and :mod:`agents` (no torch, no SB3), so the wrapped env can
be built, checked and stepped without the ``rl`` extra.

Timing. The base controller runs at the env's control rate (1 kHz: one ``predict`` per env step);
the residual ``a`` is chosen every ``policy_period`` (default 10 ms) and held in between, so one
wrapper step is ``n_hold = policy_period / dt`` env steps and an episode of 4 s is 400 decisions.
The wrapper's reward is the **mean** over those env steps of the per-step reward below (so its scale
does not depend on ``n_hold``).

Reward (per env step, then averaged over the hold)::

    r = -mean_i min(|e_i| / error_scale, error_clip)          tracking (true error, m)
        - residual_weight * mean_i a_i^2                        residual magnitude
        - rate_weight * mean_i ((a_i - a_prev_i) / 2)^2         residual rate (per decision)

plus, once per decision, the chatter term::

    r_tv = -tv_weight * mean_i TV_i,   TV_i = u_max_i * sum_k |u_k,i - u_k-1,i| / (m * dt)   [V/s]

the total variation of the **applied** command over the hold's ``m`` env steps (``m = n_hold``
except for a hold cut short by the end of the episode), in volts per second: the unit of the
harness's ``u_total_variation``, so ``mean`` over an episode of ``TV_i`` is that metric over the
whole episode. ``u_k-1`` of a hold's first step is the last applied command of the previous
decision; at the first step of an episode it is that step's own command (no jump is counted
from before the episode, as ``np.diff`` over the episode's commands counts none),

and, when the plant terminates (end stop, cavitation), ``-error_clip * (decisions left)``, so ending
an episode early is never cheaper than tracking badly to its end. The terms go into
``info["reward_terms"]``.

Observation (per actuator, then concatenated; the raw features below, normalized by
``VecNormalize`` during training): tracking error ``e`` [mm], its mean over the last hold [mm],
velocity error ``ydot - yd_1`` [cm/s], the reference ``y_d`` and its first three derivatives
(layout scaling), the base command ``u_base`` (normalized, x10), the previous residual ``a``, and
with ``include_pressures`` the two chamber pressures (layout scaling).

``info`` of every wrapper step holds, per env step of the hold, ``u_base``, ``residual``
(``scale * a``) and ``u_applied`` (normalized commands, arrays ``(n_hold, n_actuators)``), ``reward_terms``,
``mean_abs_error_mm`` (mean over actuators and the episode so far of ``|e|``, for
``Monitor(info_keywords=...)``), plus the last env step's info (``e``, ``constraints``, ...).

Safe residual: a residual action with a non-finite entry (a diverged policy) is replaced by zero,
so the base command is applied for that hold (and the residual rate is taken from zero);
``info["residual_nonfinite"]`` flags the decision and ``info["residual_nonfinite_count"]`` counts
such decisions in the episode.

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

from ehagym.envs import layout
from ehagym.physics.params import CONFIG, params_from_dict

__all__ = [
    "FEATURES",
    "ResidualCore",
    "ResidualSettings",
    "ResidualWrapper",
    "SeedSchedule",
    "n_features",
    "resolve_base_config",
]

#: Features per actuator without pressures (see the module docstring), in order.
FEATURES = ("e_mm", "e_hold_mm", "edot_cms", "y_d", "yd_1", "yd_2", "yd_3", "u_base_x10", "a_prev")
#: Extra features per actuator with ``include_pressures``.
PRESSURE_FEATURES = ("p_a", "p_b")

_I = {name: layout.NAMES.index(name) for name in layout.NAMES}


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


def n_features(n_actuators: int, include_pressures: bool) -> int:
    """Length of the residual observation."""
    return n_actuators * (len(FEATURES) + (len(PRESSURE_FEATURES) if include_pressures else 0))


def hold_steps(policy_period: float, dt: float) -> int:
    """Env steps per residual decision: ``policy_period / dt``, which must be a positive integer.

    Raises
    ------
    ValueError
        If ``policy_period`` [s] is not a positive multiple of the control period ``dt`` [s].
    """
    ratio = policy_period / dt
    n_hold = int(round(ratio))
    if n_hold < 1 or abs(ratio - n_hold) > 1e-6 * max(1.0, ratio):
        raise ValueError(
            f"residual.policy_period={policy_period} s is not a positive multiple of the env's "
            f"control period dt={dt} s"
        )
    return n_hold


def make_base(settings: ResidualSettings, env: Any) -> Any:
    """The base controller of ``settings`` for ``env`` (a single or a vector env), or ``None`` (pure RL)."""
    if settings.base is None:
        return None
    from agents.base import make_controller

    return make_controller(settings.base, env, config=settings.base_config_mapping(), log_signals=False)


class ResidualCore:
    """The shared mechanics of the wrapper and of the harness controller (one env, no policy).

    Keeps the base controller, the held residual and the features, so that training (the wrapper)
    and evaluation (:class:`agents.residual.controller.ResidualController`) apply exactly the same
    commands for the same residual actions.

    Parameters
    ----------
    env : gymnasium.Env
        The inner env (anything exposing ``env.unwrapped.dt`` / ``n_actuators`` / nominal params).
    settings : ResidualSettings
        Residual settings.
    """

    def __init__(self, env: gym.Env, settings: ResidualSettings) -> None:
        u = env.unwrapped
        self.settings = settings
        self.n_actuators = int(u.n_actuators)
        self.dt = float(u.dt)
        self.n_hold = hold_steps(settings.policy_period, self.dt)
        self.base = make_base(settings, env)
        self.scale = np.float32(settings.scale)
        #: valve voltage range per actuator [V] (the applied command times it is in volts)
        self.u_max = np.array([float(p.u_max) for p in u.nominal_actuator_params], dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Start of an episode: reset the base controller, zero the residual and the error sum."""
        if self.base is not None:
            self.base.reset()
        self.a = np.zeros(self.n_actuators, dtype=np.float32)
        self.a_prev = np.zeros(self.n_actuators, dtype=np.float32)
        self.u_base = np.zeros(self.n_actuators, dtype=np.float32)
        self._e_sum = np.zeros(self.n_actuators)
        self._e_n = 0
        self._e_hold = np.zeros(self.n_actuators)
        self.n_nonfinite = 0

    def observe(self, obs: NDArray) -> NDArray[np.float32]:
        """Take the env's observation after an env step (or the reset): advance the base controller.

        Must be called exactly once per env observation; it computes ``u_base`` for the next env step.
        """
        if self.base is not None:
            self.u_base = np.asarray(self.base.predict(obs)[0], dtype=np.float32).reshape(self.n_actuators)
        per = np.asarray(obs, dtype=np.float64).reshape(self.n_actuators, layout.N_FIELDS)
        self._e_sum += per[:, _I["e"]]
        self._e_n += 1
        return self.u_base

    def decide(self, a: NDArray) -> bool:
        """A new residual action ``a`` in ``[-1, 1]`` (clipped), held for the next ``n_hold`` env steps.

        A policy output with a non-finite entry is replaced by zero (the base command is applied
        for the hold) and counted in :attr:`n_nonfinite`; returns whether ``a`` was finite.
        """
        a = np.asarray(a, dtype=np.float32).reshape(self.n_actuators)
        finite = bool(np.isfinite(a).all())
        if not finite:
            a = np.zeros(self.n_actuators, dtype=np.float32)
            self.n_nonfinite += 1
        a = np.clip(a, -1.0, 1.0)
        self.a_prev = self.a
        self.a = a.astype(np.float32)
        # mean error over the hold that just ended (the last decision's period)
        if self._e_n:
            self._e_hold = self._e_sum / self._e_n
        self._e_sum = np.zeros(self.n_actuators)
        self._e_n = 0
        return finite

    def command(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Return ``(u_applied, residual)`` for the next env step (normalized)."""
        res = (self.scale * self.a).astype(np.float32)
        if self.base is None:
            u = np.clip(res, -1.0, 1.0).astype(np.float32)
        else:
            u = np.clip(self.u_base + res, -1.0, 1.0).astype(np.float32)
        return u, res

    def features(self, obs: NDArray) -> NDArray[np.float32]:
        """Residual observation for the env observation ``obs`` (after :meth:`observe` of it)."""
        per = np.asarray(obs, dtype=np.float64).reshape(self.n_actuators, layout.N_FIELDS)
        sc = layout.SCALE
        e = per[:, _I["e"]] * sc[_I["e"]]
        edot = per[:, _I["ydot"]] * sc[_I["ydot"]] - per[:, _I["yd_1"]] * sc[_I["yd_1"]]
        cols = [
            e * 1e3,
            self._e_hold * sc[_I["e"]] * 1e3,
            edot * 1e2,
            per[:, _I["y_d"]],
            per[:, _I["yd_1"]],
            per[:, _I["yd_2"]],
            per[:, _I["yd_3"]],
            self.u_base.astype(np.float64) * 10.0,
            self.a.astype(np.float64),
        ]
        if self.settings.include_pressures:
            cols += [per[:, _I["p_a"]], per[:, _I["p_b"]]]
        return np.stack(cols, axis=-1).reshape(-1).astype(np.float32)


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
    Observation: ``Box(-inf, inf, (n_features,), float32)`` (see the module docstring); the raw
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
        self._obs: NDArray | None = None
        self._decisions_left = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset the env (a scheduled seed if ``seeds`` was given) and the base controller."""
        if self.schedule is not None and not (options and "episode" in options):
            if seed is not None:
                self.schedule.reseed(seed)
            seed = self.schedule.next()
        obs, info = self.env.reset(seed=seed, options=options)
        self.core.reset()
        self.core.observe(obs)
        self._obs = obs
        self._err_sum, self._err_n = 0.0, 0
        self._u_last: NDArray[np.float64] | None = None  # applied command of the last env step
        u = self.env.unwrapped
        max_steps = int(getattr(u, "max_steps", 0) or 0)
        self._decisions_left = -(-max_steps // self.n_hold) if max_steps else 0
        info = dict(info)
        info["u_base"] = self.core.u_base.copy()
        return self.core.features(obs), info

    def step(self, action: NDArray) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Hold the residual ``action`` for ``n_hold`` env steps; return the mean reward."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"residual action must have shape {self.action_space.shape}, got {action!r}")
        s = self.settings
        finite = self.core.decide(a)
        a_now, a_prev = self.core.a, self.core.a_prev
        n = self.core.n_actuators
        ub = np.empty((self.n_hold, n), np.float32)
        res = np.empty((self.n_hold, n), np.float32)
        ua = np.empty((self.n_hold, n), np.float32)
        track = 0.0
        k = 0
        terminated = truncated = False
        info: dict[str, Any] = {}
        obs = self._obs
        tv = np.zeros(n)
        for k in range(self.n_hold):  # noqa: B007 - k is used after the loop
            ub[k] = self.core.u_base
            u, res[k] = self.core.command()
            ua[k] = u
            u64 = ua[k].astype(np.float64)
            tv += np.abs(u64 - (u64 if self._u_last is None else self._u_last))
            self._u_last = u64
            obs, _, terminated, truncated, info = self.env.step(u)
            e = np.asarray(info["e"], dtype=float)
            track += float(np.minimum(np.abs(e) / s.error_scale, s.error_clip).mean())
            self._err_sum += float(np.abs(e).mean())
            self._err_n += 1
            self.core.observe(obs)
            if terminated or truncated:
                break
        m = k + 1
        self._obs = obs
        self._decisions_left -= 1
        r_track = -track / m
        r_res = -s.residual_weight * float(np.mean(a_now.astype(float) ** 2))
        r_rate = -s.rate_weight * float(np.mean(((a_now.astype(float) - a_prev) / 2.0) ** 2))
        r_tv = -s.tv_weight * float(np.mean(tv * self.core.u_max / (m * self.core.dt)))
        r_term = -s.error_clip * max(self._decisions_left, 0) if terminated else 0.0
        reward = r_track + r_res + r_rate + r_tv + r_term
        info = dict(info)
        info.update(
            u_base=ub[:m], residual=res[:m], u_applied=ua[:m],
            reward_terms={"tracking": r_track, "residual": r_res, "rate": r_rate, "tv": r_tv,
                          "termination": r_term},
            mean_abs_error_mm=self._err_sum / max(self._err_n, 1) * 1e3,
            residual_nonfinite=not finite, residual_nonfinite_count=self.core.n_nonfinite,
        )
        return self.core.features(obs), float(reward), bool(terminated), bool(truncated), info
