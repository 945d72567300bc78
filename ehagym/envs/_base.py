"""Gymnasium ``Env`` base shared by ``EHA-v0`` and ``HydraulicArm-v0`` (a :class:`BatchSim` of one env)."""

from __future__ import annotations

import copy
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from ehagym.envs import layout
from ehagym.envs._core import BatchSim, PlantModel, parse_reset_options
from ehagym.physics.params import EHAParams
from ehagym.spec import ScenarioSpec

__all__ = ["HydraulicEnv", "validate_action"]


def validate_action(action: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Return ``action`` as a float64 array of ``shape``; raise :class:`ValueError` if not one or not finite.

    An action of complex or object dtype is refused (it is not a valve command).

    Values outside ``[-1, 1]`` are accepted here and clipped by the environment.
    """
    try:
        raw = np.asarray(action)
    except (TypeError, ValueError) as err:
        raise ValueError(f"action must be a numeric array of shape {shape}, got {action!r}") from err
    if raw.dtype.kind not in "biuf":  # complex parts would be dropped, objects converted silently
        raise ValueError(f"action must be real numbers (a float array of shape {shape}), got dtype "
                         f"{raw.dtype}: {action!r}")
    a = raw.astype(np.float64, copy=False)
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got shape {a.shape}: {action!r}")
    if not (all(map(math.isfinite, a.tolist())) if a.ndim == 1 and a.size <= 16 else np.isfinite(a).all()):
        raise ValueError(
            f"action must be finite (no NaN or inf), got {action!r}; it never reaches the physics"
        )
    return a


class EnvAttributes:
    """Attributes the controllers and the harness read, shared by the single and the vector envs.

    Needs ``self._cfg`` (:class:`~ehagym.spec.ScenarioSpec`), ``self._model`` (:class:`PlantModel`) and
    ``self._sim`` (:class:`BatchSim`).
    """

    _cfg: ScenarioSpec
    _model: PlantModel
    _sim: BatchSim

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self._cfg.integration.control_period

    @property
    def n_actuators(self) -> int:
        """Number of actuators (1: single EHA, 2: arm)."""
        return self._model.n_actuators

    @property
    def nominal_actuator_params(self) -> tuple[EHAParams, ...]:
        """Nominal Table I model of each actuator, as the paper's controller sees it (never the truth)."""
        return self._model.nominal_actuator_params

    @property
    def k_c1(self) -> float:
        """Configured position-error barrier ``k_c1`` [m]."""
        return self._cfg.reward.k_c1

    @property
    def x3bar_bounds(self) -> tuple[float, float]:
        """Configured load-pressure bounds ``(lower, upper)`` [Pa]: Remark 4's, ``x3bar_margin`` inside."""
        return float(self._sim.x3bar_lo.max()), float(self._sim.x3bar_hi.min())


class HydraulicEnv(EnvAttributes, gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Common machinery of the hydraulic environments (see :class:`ehagym.envs.eha_env.EHAEnv`)."""

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(self, model: PlantModel, cfg: ScenarioSpec, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self._model = model
        self._cfg = cfg
        self._sim = BatchSim(model, 1, cfg)
        n = model.n_actuators
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        high = layout.obs_high(n)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.render_mode = render_mode
        self._renderer: Any = None
        self._last_info: dict[str, Any] | None = None
        self._episode: dict[str, Any] | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_renderer"] = None  # windows and surfaces do not pickle
        return state

    @property
    def max_steps(self) -> int:
        """Control steps per episode (``episode_length / control_period``)."""
        return self._cfg.max_steps

    @property
    def config(self) -> ScenarioSpec:
        """The resolved settings (the scenario spec with the keyword arguments applied)."""
        return self._cfg

    @property
    def episode(self) -> dict[str, Any] | None:
        """Record of the current episode (as returned in ``info["episode"]`` by :meth:`reset`)."""
        return copy.deepcopy(self._episode)

    @property
    def state(self) -> NDArray[np.float64]:
        """True plant state (a copy), SI."""
        return self._sim.x[0].copy()

    @property
    def t(self) -> float:
        """Time since the start of the episode [s]."""
        return float(self._sim.k[0] * self.dt)

    @property
    def backend(self) -> str:
        """Physics path in use: ``"numba"``, the compiled kernels (the only one)."""
        return self._sim.stepper.backend

    # ---- Gymnasium API ---------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode; see the class docstring (Starting State, Arguments)."""
        super().reset(seed=seed)
        opts = parse_reset_options(options)
        ep = self._sim.reset_env(0, self.np_random, opts)
        obs, info = self._sim.observe_reset(np.array([0]), single=True)
        self._episode = ep.record
        info["episode"] = copy.deepcopy(ep.record)
        self._last_info = info
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Advance one control period with the normalized valve command ``action`` (clipped to [-1, 1])."""
        a = validate_action(action, self.action_space.shape)
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        obs1, reward1, term1, trunc1, info = self._sim.step(a[None], single=True)
        self._last_info = info
        if self.render_mode == "human":
            self.render()
        return obs1, reward1, term1, trunc1, info

    def render(self) -> NDArray[np.uint8] | None:
        """Draw the current state (``rgb_array``: returns an ``(H, W, 3)`` uint8 image)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        if self._last_info is None:
            raise RuntimeError("call reset() before render()")
        from ehagym.envs import render as render_mod

        if self._renderer is None:
            self._renderer = render_mod.Renderer(self._model, self.render_mode, self.metadata["render_fps"])
        return self._renderer.draw(self._sim.x[0], self._last_info, self._sim.episodes[0])

    def close(self) -> None:
        """Release the renderer (safe to call twice)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
