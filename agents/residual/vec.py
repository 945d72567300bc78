"""Residual envs as a stable-baselines3 ``VecEnv`` on the batched physics: :func:`make_vec_env`.

``make_vec_env(env_id, n_envs, base="blf_dsc", batched=True)`` runs ``n_envs`` residual envs
(:class:`agents.residual.wrapper.ResidualWrapper`: ``u = clip(u_base + scale * a, -1, 1)``, the
residual held over ``n_hold`` env steps) as one :class:`ResidualVecEnv`: every env step of a hold
is one call of the ehagym vector env (``gymnasium.make_vec(env_id, vectorization_mode=
"vector_entry_point")``, one physics call for all envs) and one batched call of the base
controller (:meth:`agents.base.MultiActuatorController.predict_rows`). ``batched=False`` builds the
same envs as a ``DummyVecEnv`` of single ``ResidualWrapper`` envs, one after the other; both run
the mechanics of :class:`agents.residual.core.ResidualCore` (with ``n_envs`` rows, or one row per
wrapper) and give the same transitions bit for bit (observations, rewards, dones, infos;
``tests/test_residual_vec.py``). This module imports stable-baselines3 (the ``rl`` extra).

SB3's ``VecEnv`` contract: an env whose episode ended is reset in the same ``step_wait``; its
last observation is ``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]`` is
``truncated and not terminated``; rewards are float32 (as ``DummyVecEnv`` stores them).

An env that ends part-way through a hold (termination at an env step that is not the hold's last)
sits out the rest of the hold: the vector env keeps stepping every sub-env, so that sub-env is put
back to the start of its ended episode (a replay of its record, which draws nothing from its
generator) and stepped with the valve closed, its results discarded; it is reset to its next
episode at the end of the hold, as a single env is reset by ``DummyVecEnv``.

Episode seeds: with ``seeds`` (a sequence or range), env ``i`` draws each episode's seed from
``seeds`` with a :class:`agents.residual.wrapper.SeedSchedule` started at ``seed + i`` (cyclic
with ``cycle``); without, env ``i``'s first episode is seeded ``seed + i`` and later ones continue
its generator. ``VecEnv.seed(s)`` restarts both at the next ``reset()`` as for ``DummyVecEnv``.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from agents.residual.core import ResidualCore, n_features
from agents.residual.wrapper import ResidualSettings, ResidualWrapper, SeedSchedule
from ehagym.envs import layout

__all__ = ["ResidualVecEnv", "make_vec_env", "unbatch_info", "unbatch_rows"]

# ``BASES``, the usual base controllers of :func:`make_vec_env` (None and the registered laws,
# :func:`ehagym.registry.laws`; any name of :data:`agents.base.REGISTRY` works), is read from the
# entry points on access.


def unbatch_info(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Row ``i`` of a batched info dict of the ehagym vector env, as the single env gives it.

    Nested dicts are unbatched too; 1-D rows become Python scalars, other rows are copied;
    Gymnasium's ``_key`` masks are dropped.
    """
    return unbatch_rows(info, np.array([i]))[0]


def _column_rows(info: dict[str, Any], idx: NDArray[np.intp]) -> list[dict[str, Any]]:
    keys: list[str] = []
    cols: list[list[Any]] = []
    for k, v in info.items():
        if k.startswith("_"):
            continue
        keys.append(k)
        if type(v) is dict:
            cols.append(_column_rows(v, idx))
        elif type(v) is np.ndarray and v.ndim == 1 and v.dtype != object:
            cols.append(v[idx].tolist())  # Python scalars, as the single env's unbatched info
        elif type(v) is np.ndarray and v.dtype == object:
            cols.append([copy.deepcopy(x) for x in v[idx]])
        else:
            cols.append(list(v[idx]))  # rows of a fresh copy
    return [dict(zip(keys, vals, strict=True)) for vals in zip(*cols, strict=True)]


def unbatch_rows(info: dict[str, Any], idx: NDArray[np.intp]) -> list[dict[str, Any]]:
    """Rows ``idx`` of a batched info dict (see :func:`unbatch_info`), one dict per row."""
    return _column_rows(info, np.asarray(idx, dtype=np.intp))


class ResidualVecEnv(VecEnv):
    """``n_envs`` residual envs on one ehagym vector env (see the module docstring).

    The mechanics are :class:`agents.residual.core.ResidualCore`'s over ``n_envs`` rows
    (:meth:`~agents.residual.core.ResidualCore.hold`); this class adds the vector env, the resets
    and SB3's ``VecEnv`` contract.

    Parameters
    ----------
    env_id : str
        An ehagym env id with a ``vector_entry_point``.
    n_envs : int
        Number of envs.
    settings : ResidualSettings
        Residual settings (``settings.base`` is the base controller, None for pure RL).
    seed : int
        Seed of the first episodes (or of the seed schedules).
    env_kwargs : dict or None
        Arguments of the env (as for ``gymnasium.make``).
    seeds : sequence of int or range or None
        Episode seeds to draw from (None: each env's own generator).
    cycle : bool
        Go through ``seeds`` in order.
    """

    def __init__(self, env_id: str, n_envs: int, settings: ResidualSettings, seed: int = 0,
                 env_kwargs: dict[str, Any] | None = None, seeds: Sequence[int] | range | None = None,
                 cycle: bool = False) -> None:
        import ehagym  # noqa: F401 - registers the ids

        self.vec = gym.make_vec(env_id, num_envs=int(n_envs), vectorization_mode="vector_entry_point",
                                **dict(env_kwargs or {}))
        self.settings = settings
        self.core = ResidualCore(self.vec, settings, int(n_envs))
        self.n_actuators = n = self.core.n_actuators
        self.dt = self.core.dt
        self.n_hold = self.core.n_hold
        self.base = self.core.base
        self.render_mode = None
        obs_space = spaces.Box(-np.inf, np.inf, (n_features(n, settings.include_pressures),), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        super().__init__(int(n_envs), obs_space, act_space)
        self.schedules = (None if seeds is None else
                          [SeedSchedule(seeds, seed + i, cycle) for i in range(self.num_envs)])
        self.seed(seed)
        self._records: list[Any] = [None] * self.num_envs
        self._obs: NDArray | None = None
        self._feats: NDArray[np.float32] | None = None
        self._actions: NDArray | None = None

    # ---- resets ----------------------------------------------------------------------------------
    def _reset_envs(self, envs: NDArray[np.intp], seeds: list[int | None]) -> list[dict[str, Any]]:
        """Reset ``envs`` to new episodes; return their reset infos."""
        n = self.num_envs
        ep_seeds: list[int | None] = [None] * n
        for i in envs.tolist():
            ep_seeds[i] = seeds[i] if self.schedules is None else self.schedules[i].episode_seed(seeds[i])
        if len(envs) == n:
            obs, info = self.vec.reset(seed=ep_seeds)
        else:
            mask = np.zeros(n, bool)
            mask[envs] = True
            obs, info = self.vec.reset(seed=ep_seeds, options={"reset_mask": mask})
        rows = obs[envs]
        self._obs[envs] = rows
        self._feats[envs] = self.core.start(rows, envs)
        infos = unbatch_rows(info, envs)
        for i, ri in zip(envs.tolist(), infos, strict=True):
            self._records[i] = info["episode"][i]
            ri["u_base"] = self.core.u_base[i].copy()
        return infos

    def _park(self, mask: NDArray[np.bool_]) -> None:
        """Put the ended sub-envs of ``mask`` back to the start of their episode (no draw)."""
        eps = [self._records[i] if mask[i] else None for i in range(self.num_envs)]
        self.vec.reset(options={"reset_mask": mask.copy(), "episode": eps})

    def reset(self) -> NDArray[np.float32]:
        """Reset every env (seeds from :meth:`seed` are used once); return the observations."""
        n = self.num_envs
        if self._obs is None:
            self._obs = np.zeros((n, self.n_actuators * layout.N_FIELDS), np.float32)
            self._feats = np.zeros((n,) + self.observation_space.shape, np.float32)
        envs = np.arange(n)
        infos = self._reset_envs(envs, list(self._seeds))
        for i, ri in enumerate(infos):
            self.reset_infos[i] = ri
        self._reset_seeds()
        self._reset_options()
        return self._feats.copy()

    # ---- steps -----------------------------------------------------------------------------------
    def step_async(self, actions: NDArray) -> None:
        """Store the residual actions ``(n_envs, n_actuators)`` of the next :meth:`step_wait`."""
        self._actions = actions

    def _step(self, u: NDArray[np.float32]) -> tuple[NDArray, NDArray, NDArray[np.bool_], NDArray[np.bool_],
                                                     dict[str, Any]]:
        obs, _, te, tr, info = self.vec.step(u)
        return obs, info["e"], te, tr, info

    def step_wait(self) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_],
                                 list[dict[str, Any]]]:
        """Hold the residual actions for ``n_hold`` env steps in every env (see the module docstring)."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        n, na = self.num_envs, self.n_actuators
        a = np.asarray(self._actions, dtype=np.float32)
        if a.shape != (n, na):
            raise ValueError(f"residual actions must have shape ({n}, {na}), got {a.shape}")
        hold = self.core.hold(a, self._step, unbatch_rows, self._park)
        infos = hold.infos
        for info, tl in zip(infos, (hold.truncated & ~hold.terminated).tolist(), strict=True):
            info["TimeLimit.truncated"] = tl
        self._obs, self._feats = hold.obs, hold.features
        dones = hold.terminated | hold.truncated
        if dones.any():
            ended = np.flatnonzero(dones)
            for i in ended.tolist():
                infos[i]["terminal_observation"] = self._feats[i].copy()
            new_infos = self._reset_envs(ended, [None] * n)
            for i, ri in zip(ended.tolist(), new_infos, strict=True):
                self.reset_infos[i] = ri
        return self._feats.copy(), hold.rewards.astype(np.float32), dones, infos

    # ---- VecEnv plumbing -------------------------------------------------------------------------
    def close(self) -> None:
        """Close the vector env."""
        self.vec.close()

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int | np.integer):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """An attribute of the residual env (the same for every env index)."""
        if attr_name == "render_mode":
            return [None for _ in self._indices(indices)]
        if hasattr(self, attr_name):
            value = getattr(self, attr_name)
        else:
            value = getattr(self.vec.unwrapped, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Attributes are shared by all envs of the batch: setting one per env is not supported."""
        raise AttributeError(f"ResidualVecEnv cannot set {attr_name!r} per env; its envs share one batch")

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the underlying vector env once per requested index."""
        fn = getattr(self.vec.unwrapped, method_name)
        return [fn(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """No Gymnasium wrapper is involved (use ``VecMonitor`` for episode statistics)."""
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[NDArray | None]:
        """Rendering is not supported on the batched residual env."""
        return [None for _ in range(self.num_envs)]


def _settings(base: str | None, residual_kwargs: dict[str, Any] | ResidualSettings | None
              ) -> ResidualSettings:
    if isinstance(residual_kwargs, ResidualSettings):
        d = dataclasses.asdict(residual_kwargs)
    else:
        d = dict(residual_kwargs or {})
    if "base" in d and d["base"] != base:
        raise ValueError(f"residual_kwargs['base']={d['base']!r} contradicts base={base!r}; pass the base "
                         "controller only as base")
    d["base"] = base
    return ResidualSettings.from_dict(d)


def make_vec_env(
    env_id: str,
    n_envs: int,
    base: str | None = "blf_dsc",
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    residual_kwargs: dict[str, Any] | ResidualSettings | None = None,
    batched: bool = True,
    seeds: Sequence[int] | range | None = None,
    cycle: bool = False,
) -> Any:
    """``n_envs`` residual envs on ``base`` as a stable-baselines3 ``VecEnv`` (module docstring).

    Parameters
    ----------
    env_id : str
        ``"ehagym/HydraulicArm-v0"`` or ``"ehagym/EHA-v0"``.
    n_envs : int
        Number of envs (>= 1).
    base : str or None
        Base controller (``BASES``, or any name of :data:`agents.base.REGISTRY`); None: pure
        RL, ``u = clip(scale * a, -1, 1)``.
    seed : int
        Env ``i``'s first episode is seeded ``seed + i`` (with ``seeds``: its schedule's order).
    env_kwargs : dict or None
        Arguments of the env (``randomize``, ``episode_length``, ...).
    residual_kwargs : dict or ResidualSettings or None
        Fields of :class:`agents.residual.wrapper.ResidualSettings` other than ``base``.
    batched : bool
        True: one :class:`ResidualVecEnv` on the ehagym vector env; False: a ``DummyVecEnv`` of
        single :class:`agents.residual.wrapper.ResidualWrapper` envs (the same transitions).
    seeds : sequence of int or range or None
        Episode seeds to draw from (training or held-out seeds).
    cycle : bool
        Go through ``seeds`` in order (evaluation).

    Returns
    -------
    stable_baselines3.common.vec_env.VecEnv
    """
    from agents.base import REGISTRY

    if base is not None and base not in REGISTRY:
        raise ValueError(f"unknown base controller {base!r}; valid are None or one of {list(REGISTRY)}")
    if isinstance(n_envs, bool) or int(n_envs) != n_envs or n_envs < 1:
        raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
    settings = _settings(base, residual_kwargs)
    kwargs = dict(env_kwargs or {})
    if batched:
        return ResidualVecEnv(env_id, int(n_envs), settings, seed=seed, env_kwargs=kwargs, seeds=seeds,
                              cycle=cycle)
    import ehagym  # noqa: F401 - registers the ids

    def thunk(i: int) -> Any:
        def f() -> gym.Env:
            env = gym.make(env_id, **kwargs)
            return ResidualWrapper(env, settings, seeds=seeds, schedule_seed=seed + i, cycle=cycle)
        return f

    venv = DummyVecEnv([thunk(i) for i in range(int(n_envs))])
    venv.seed(seed)
    return venv


def __getattr__(name: str) -> Any:
    if name == "BASES":
        from ehagym import registry

        return (None, *registry.laws())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
