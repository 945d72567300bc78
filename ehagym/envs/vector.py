"""Batched vector environments: one physics call per batch, Gymnasium's vector API, next-step autoreset.

:class:`EHAVectorEnv` and :class:`HydraulicArmVectorEnv` run ``num_envs`` episodes of
``EHA-v0`` / ``HydraulicArm-v0`` in one :class:`ehagym.envs._core.BatchSim`, the same code the
single environments use (a single env is a batch of one), so sub-env ``i`` matches a single env
seeded ``seed + i`` step for step, bit for bit.

* Spaces: ``single_action_space`` / ``single_observation_space`` as the single env,
  batched with :func:`gymnasium.vector.utils.batch_space`.
* ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i`` (a list seeds each); ``seed=None`` keeps
  each sub-env's generator running. ``options``: ``"episode"`` (a list of ``num_envs`` episode
  records or ``None`` entries, replayed as in the single env), ``"start"`` and ``"reset_mask"``
  (a boolean array: reset only those sub-envs). ``info["episode"]`` is an object array of the
  records, with the mask ``info["_episode"]``.
* Autoreset (``AutoresetMode.NEXT_STEP``): the step after a sub-env terminated or truncated resets
  it (drawing from its own generator) instead of stepping it; it returns the first observation of
  the new episode with reward 0, ``terminated = truncated = False``, and its new record in
  ``info["new_episode"]`` (mask ``info["_new_episode"]``; not ``"episode"``, the key Gymnasium's
  ``RecordEpisodeStatistics`` uses for its statistics).
* ``step`` info: the single env's keys with a leading batch axis (``info["e"]`` is
  ``(num_envs, n_actuators)``, ``info["reward_terms"]["tracking"]`` is ``(num_envs,)``...).
* Truncation at ``min(episode_length / control_period, max_episode_steps)`` steps.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from ehagym.envs import layout
from ehagym.envs._base import EnvAttributes, validate_action
from ehagym.envs._core import BatchSim, PlantModel, parse_reset_options
from ehagym.spec import ArmSpec, EHASpec, ScenarioSpec

__all__ = ["EHAVectorEnv", "HydraulicArmVectorEnv", "HydraulicVectorEnv"]


def _set_rows(dst: dict[str, Any], src: dict[str, Any], idx: NDArray[np.intp]) -> None:
    for k, v in src.items():
        if k not in dst:
            continue
        if isinstance(v, dict):
            _set_rows(dst[k], v, idx)
        else:
            dst[k][idx] = v


def _zero_rows(d: dict[str, Any], idx: NDArray[np.intp]) -> None:
    for v in d.values():
        v[idx] = 0.0


class HydraulicVectorEnv(EnvAttributes, VectorEnv):
    """Batched environment over a :class:`~ehagym.envs._core.PlantModel` (see the module docstring)."""

    metadata: dict[str, Any] = {
        "render_modes": ["rgb_array"],
        "render_fps": 50,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        model: PlantModel,
        cfg: ScenarioSpec,
        num_envs: int,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self._model = model
        self._cfg = cfg
        self.num_envs = int(num_envs)
        self._sim = BatchSim(model, self.num_envs, cfg)
        if max_episode_steps is not None:
            if int(max_episode_steps) != max_episode_steps or max_episode_steps < 1:
                raise ValueError(f"max_episode_steps must be a positive int, got {max_episode_steps!r}")
            self._sim.max_steps = min(self._sim.max_steps, int(max_episode_steps))
        n = model.n_actuators
        self.single_action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        high = layout.obs_high(n)
        self.single_observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.render_mode = render_mode
        self._rngs: list[np.random.Generator] | None = None
        self._prev_done = np.zeros(self.num_envs, dtype=bool)
        self._obs: NDArray[np.float32] | None = None
        self._renderers: list[Any] | None = None
        self._last_info: dict[str, Any] | None = None

    # ---- attributes: dt, n_actuators, nominal_actuator_params, k_c1, x3bar_bounds (EnvAttributes)
    @property
    def max_steps(self) -> int:
        """Control steps per episode."""
        return self._sim.max_steps

    @property
    def backend(self) -> str:
        """Physics path in use."""
        return self._sim.stepper.backend

    @property
    def states(self) -> NDArray[np.float64]:
        """True plant states ``(num_envs, n_state)`` (a copy)."""
        return self._sim.x.copy()

    # ---- API -------------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset all sub-envs (or those of ``options["reset_mask"]``); see the module docstring."""
        n = self.num_envs
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        episodes = opts.pop("episode", None)
        opts = parse_reset_options(opts)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(
                    f"options['reset_mask'] must be a boolean array of shape ({n},), got {mask!r}"
                )
        if episodes is not None:
            if not isinstance(episodes, list | tuple) or len(episodes) != n:
                raise ValueError(
                    f"options['episode'] must be a list of {n} episode records (or None entries)"
                )
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
            self._np_random, self._np_random_seed = seeding.np_random(int(seed))
        elif isinstance(seed, list | tuple) and len(seed) == n:
            seeds = list(seed)
        else:
            raise ValueError(f"seed must be None, an int or a list of {n} ints, got {seed!r}")
        if self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        else:
            for i, s in enumerate(seeds):
                if s is not None and mask[i]:
                    self._rngs[i] = seeding.np_random(s)[0]
        idx = np.flatnonzero(mask)
        records = np.empty(n, dtype=object)
        for i in idx:
            o = dict(opts)
            if episodes is not None and episodes[i] is not None:
                o["episode"] = episodes[i]
            ep = self._sim.reset_env(int(i), self._rngs[i], parse_reset_options(o))
            records[i] = copy.deepcopy(ep.record)
        obs_r, info_r = self._sim.observe_reset(idx)
        if self._obs is None or len(idx) == n:
            self._obs = np.zeros((n,) + self.single_observation_space.shape, dtype=np.float32)
        self._obs[idx] = obs_r
        self._prev_done[idx] = False
        if len(idx) == n:
            info = info_r
        else:
            info = {"_reset": mask.copy(), **_expand(info_r, idx, n)}
        info["episode"] = records
        info["_episode"] = mask.copy()
        self._last_info = info
        return self._obs.copy(), info

    def step(
        self, actions: NDArray[np.float32]
    ) -> tuple[
        NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]
    ]:
        """Step every sub-env; sub-envs that ended on the previous step are reset instead."""
        a = validate_action(actions, self.action_space.shape)
        if self._rngs is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self._sim.step(a, skip=self._prev_done)
        done_prev = np.flatnonzero(self._prev_done)
        if len(done_prev):
            records = np.empty(self.num_envs, dtype=object)
            for i in done_prev:
                ep = self._sim.reset_env(int(i), self._rngs[i], {})
                records[i] = copy.deepcopy(ep.record)
            obs_r, info_r = self._sim.observe_reset(done_prev)
            obs[done_prev] = obs_r
            reward[done_prev] = 0.0
            terminated[done_prev] = False
            truncated[done_prev] = False
            _set_rows(info, info_r, done_prev)
            _zero_rows(info["reward_terms"], done_prev)
            info["termination_reason"][done_prev] = ""
            info["new_episode"] = records
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[done_prev] = True
            info["_new_episode"] = mask
        self._prev_done = terminated | truncated
        self._obs = obs
        self._last_info = info
        return obs.copy(), reward, terminated, truncated, info

    def step_arrays(
        self, actions: NDArray[np.float64], envs: NDArray[np.int64]
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
        """Step only the sub-envs ``envs``, returning the step kernel's arrays (the batched harness's call).

        The other sub-envs are not integrated (an evaluation's finished episodes cost no physics
        while the others go on) and nothing autoresets: a sub-env that ended stays as it ended
        until :meth:`reset` (``options["reset_mask"]``), and :meth:`step` resets it on its next
        call as usual. Each stepped sub-env gets the numbers :meth:`step` gives it, bit for bit.

        Parameters
        ----------
        actions : ndarray
            ``(len(envs), n_actuators)`` float64 normalized actions, finite (clipped to [-1, 1]).
        envs : ndarray of int64
            Distinct sub-env indices, one per row of ``actions``.

        Returns
        -------
        obs : ndarray
            ``(len(envs), n_obs)`` float32 observations.
        vals : ndarray
            ``(N_VALS, len(envs), n_actuators)`` float64: the true outputs, measured signals,
            constraint values and applied voltage, rows :data:`ehagym.envs._kernels.VALS` (SI).
        flags : ndarray
            ``(N_FLAGS, len(envs))`` bool, rows :data:`ehagym.envs._kernels.FLAGS` (``terminated``
            row 3 and ``truncated`` row 4).
        reference : ndarray
            ``(len(envs), 5, n_actuators)``: the reference and its four derivatives after the step.
        """
        if self._rngs is None:
            raise RuntimeError("call reset() before step_arrays()")
        envs = np.ascontiguousarray(envs, dtype=np.int64)
        a = np.ascontiguousarray(actions, dtype=np.float64)
        if a.shape != (len(envs), self.single_action_space.shape[0]):
            raise ValueError(f"actions of shape {a.shape} do not match {len(envs)} env(s) x "
                             f"{self.single_action_space.shape[0]} actuator(s)")
        obs, vals, flags, ref = self._sim.step_rows(a, envs)
        self._prev_done[envs] = flags[3] | flags[4]
        return obs, vals, flags, ref

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """One ``rgb_array`` frame per sub-env."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._last_info is None:
            raise RuntimeError("call reset() before render()")
        from ehagym.envs import render as render_mod
        from ehagym.envs._core import unbatch

        if self._renderers is None:
            self._renderers = [
                render_mod.Renderer(self._model, "rgb_array", self.metadata["render_fps"])
                for _ in range(self.num_envs)
            ]
        info = {
            k: v
            for k, v in self._last_info.items()
            if not k.startswith("_") and k not in ("episode", "new_episode")
        }
        return tuple(
            r.draw(self._sim.x[i], unbatch(info, i), self._sim.episodes[i])
            for i, r in enumerate(self._renderers)
        )

    def close_extras(self, **kwargs: Any) -> None:
        """Release the renderers."""
        if self._renderers is not None:
            for r in self._renderers:
                r.close()
            self._renderers = None


def _expand(info: dict[str, Any], idx: NDArray[np.intp], n: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in info.items():
        if isinstance(v, dict):
            out[k] = _expand(v, idx, n)
        else:
            full = np.zeros((n,) + v.shape[1:], dtype=v.dtype)
            full[idx] = v
            out[k] = full
    return out


class EHAVectorEnv(HydraulicVectorEnv):
    """``num_envs`` copies of ``ehagym/EHA-v0`` in one batch (``spec`` and arguments as ``EHAEnv``)."""

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        spec: EHASpec | dict[str, Any] | None = None,
        **overrides: Any,
    ) -> None:
        from ehagym.envs.eha_env import _build

        cfg = EHASpec.from_kwargs(spec, **overrides)
        super().__init__(_build(cfg), cfg, num_envs, max_episode_steps, render_mode)


class HydraulicArmVectorEnv(HydraulicVectorEnv):
    """``num_envs`` copies of ``ehagym/HydraulicArm-v0`` in one batch (``spec`` and arguments as the env)."""

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        spec: ArmSpec | dict[str, Any] | None = None,
        **overrides: Any,
    ) -> None:
        from ehagym.envs.arm_env import _build

        cfg = ArmSpec.from_kwargs(spec, **overrides)
        super().__init__(_build(cfg), cfg, num_envs, max_episode_steps, render_mode)
