"""One actuator's law and the batch that runs it: the base classes every analytic controller uses.

Every analytic controller is a law for **one** actuator (:class:`ActuatorController`: its
constants and initial state from the config and the nominal parameters, and a compiled kernel,
:mod:`agents.kernels`) that gets the measured signals of its actuator in SI and returns a valve
voltage [V]. :class:`MultiActuatorController` runs it for every actuator of every env of a batch
in one kernel call behind the SB3 ``PolicyPredictor`` shape (:class:`ehagym.registry.Controller`),
decoding the flat observation of :mod:`ehagym.envs.layout`, and returns the normalized action
``u / u_max`` in ``[-1, 1]``.

The laws (:mod:`agents.pi`, :mod:`agents.qlf_dob`, :mod:`agents.blf_dsc`) build on this module
and declare their names with :func:`agents.base.declare`; the registry by name is read from those
declarations through the entry points, so neither this module nor :mod:`agents.base` imports a law.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ehagym.envs import layout
from ehagym.physics.params import CONFIG, EHAParams

__all__ = [
    "CONFIG_CFG",
    "E",
    "P_A",
    "P_B",
    "U_PREV",
    "X_V",
    "Y",
    "YD1",
    "YD2",
    "YD3",
    "YD4",
    "YDOT",
    "Y_D",
    "ActuatorController",
    "Meas",
    "MultiActuatorController",
]

#: pydantic config of every controller-config dataclass: the package's one settings config.
CONFIG_CFG = CONFIG

# Indices of the per-actuator measurement list (the fields of ehagym.envs.layout, in SI).
Y, YDOT, P_A, P_B, X_V, Y_D, YD1, YD2, YD3, YD4, E, U_PREV = range(layout.N_FIELDS)
Meas = list[float]


class ActuatorController:
    """Base class of a single-actuator analytic controller: its setup and its compiled law.

    A subclass builds, from its config and the nominal parameters, the law's constants
    (:meth:`constants`) and initial state (:meth:`initial_state`), and names its compiled kernel
    (:attr:`kernel`, see :mod:`agents.kernels`); :class:`MultiActuatorController` runs that kernel
    for every actuator of every env of a batch in one call.

    Parameters
    ----------
    params : EHAParams
        Nominal parameters of this actuator (what the controller believes; never the truth).
    dt : float
        Control period [s] (the env's ``dt``); the input is held over it.
    config : object
        The controller's validated config dataclass.
    k_c1 : float or None
        Position-error barrier [m] configured by the env (None: use the config's).
    x3bar_bounds : tuple of float or None
        Load-pressure bounds ``(lo, hi)`` [Pa] configured by the env (None: Remark 4 of ``params``).
    log_signals : bool
        Record the internal signals every step (see :meth:`MultiActuatorController.log`).
    """

    #: names of the internal signals recorded each step
    signals: tuple[str, ...] = ()
    #: the compiled law (signature in :mod:`agents.kernels`)
    kernel: Any = None

    def __init__(
        self,
        params: EHAParams,
        dt: float,
        config: Any,
        k_c1: float | None = None,
        x3bar_bounds: tuple[float, float] | None = None,
        log_signals: bool = True,
    ) -> None:
        if not dt > 0.0:
            raise ValueError(f"control period dt must be > 0 s, got {dt}")
        self.params = params
        self.dt = float(dt)
        self.config = config
        self.k_c1_env = None if k_c1 is None else float(k_c1)
        self.x3bar_bounds = (
            tuple(float(b) for b in x3bar_bounds) if x3bar_bounds is not None else params.x3bar_bounds
        )
        self.log_signals = log_signals

    def constants(self) -> NDArray[np.float64]:
        """The law's constants ``(n_p,)`` (the kernel's ``P`` row of this actuator)."""
        raise NotImplementedError

    def initial_state(self) -> NDArray[np.float64]:
        """The law's state at the start of an episode ``(n_s,)`` (the kernel's ``S0`` row)."""
        raise NotImplementedError

    def _units(self) -> dict[str, float]:
        """Factors from the controller's units to SI of the logged signals (default: all 1)."""
        return {}


class MultiActuatorController:
    """One compiled law for every actuator behind the :class:`Controller` protocol.

    ``predict`` accepts one flat observation ``(n_actuators * N_FIELDS,)`` or a batch
    ``(n_envs, n_actuators * N_FIELDS)`` and runs the law's kernel once for all of them; each env
    of a batch has its own law state (created on first use), and ``episode_start[i]`` resets env
    ``i``'s. The action is ``u / u_max`` clipped to ``[-1, 1]``, float32, of the observation's
    batch shape.
    """

    def __init__(self, actuators: Sequence[ActuatorController], name: str = "") -> None:
        acts = list(actuators)
        if not acts:
            raise ValueError("a controller needs at least one actuator")
        cls = type(acts[0])
        if any(type(a) is not cls for a in acts) or cls.kernel is None:
            raise ValueError("every actuator of a controller must use the same compiled law")
        self.name = name
        self._acts = acts
        self.n_actuators = len(acts)
        self._kernel = cls.kernel
        # the law's constants and initial state of one env (n_actuators rows), and their per-env
        # copies (the kernel's P and S0, one block per env, grown with the batch)
        self._P1 = np.ascontiguousarray(np.stack([np.asarray(a.constants(), dtype=np.float64) for a in acts]))
        self._S01 = np.ascontiguousarray(np.stack([np.asarray(a.initial_state(), dtype=np.float64)
                                                   for a in acts]))
        self._P = self._P1[None].copy()
        self._S0 = self._S01[None].copy()
        self._S = self._S0.copy()
        self.signals = cls.signals
        nsig = len(cls.signals)
        self._units_f = np.array([[a._units().get(k, 1.0) for k in cls.signals] for a in acts],
                                 dtype=np.float64).reshape(self.n_actuators, nsig)
        self._log = bool(acts[0].log_signals)
        self._rows: list[NDArray[np.float64]] = []
        self._width = self.n_actuators * layout.N_FIELDS
        self._out1 = np.empty((1, self.n_actuators), dtype=np.float32)
        self._sig1 = np.empty((1, self.n_actuators, nsig), dtype=np.float64)
        self._env0 = np.zeros(1, dtype=np.int64)
        self._nostart = np.zeros(1, dtype=np.bool_)

    @classmethod
    def concat(cls, controllers: Sequence[MultiActuatorController],
               counts: Sequence[int]) -> MultiActuatorController:
        """One controller driving ``counts[0]`` envs of ``controllers[0]``, then ``counts[1]`` of the next...

        The laws must share one compiled kernel and actuator count; each env keeps its own
        controller's constants and initial state (the kernel's per-env ``P`` and ``S0``), so one
        kernel call advances envs of different gains (e.g. the trials of a tuning batch) and every
        env gets the numbers its own controller gives it. Logging is off (the batched episode loop
        records the signals of every env itself, :meth:`act_rows`).
        """
        ctrls = list(controllers)
        if not ctrls or len(ctrls) != len(counts) or any(int(c) < 1 for c in counts):
            raise ValueError("concat needs one positive env count per controller")
        first = ctrls[0]
        for c in ctrls[1:]:
            if (c._kernel is not first._kernel or c._P1.shape != first._P1.shape
                    or c._S01.shape != first._S01.shape or c.signals != first.signals):
                raise ValueError("controllers concatenated into one batch must share their compiled law")
        out = copy.copy(first)
        reps = [int(n) for n in counts]
        out._P = np.ascontiguousarray(np.concatenate([np.broadcast_to(c._P1, (n,) + c._P1.shape)
                                                      for c, n in zip(ctrls, reps, strict=True)]))
        out._S0 = np.ascontiguousarray(np.concatenate([np.broadcast_to(c._S01, (n,) + c._S01.shape)
                                                       for c, n in zip(ctrls, reps, strict=True)]))
        out._S = out._S0.copy()
        out._P1, out._S01 = out._P[0].copy(), out._S0[0].copy()
        out._fixed = True
        out._log = False
        out._rows = []
        return out

    @property
    def actuators(self) -> list[ActuatorController]:
        """The per-actuator setups (parameters and config)."""
        return self._acts

    @property
    def config(self) -> Any:
        """The config of actuator 0 (the others differ from it only by their ``per_actuator`` overrides)."""
        return self._acts[0].config

    def reset(self) -> None:
        """Reset the law state of every env and clear the log."""
        self._S[:] = self._S0
        self._rows = []

    def _grow(self, n: int) -> None:
        have = self._S.shape[0]
        if n > have:
            if getattr(self, "_fixed", False):
                raise ValueError(f"this batch controller drives {have} envs; got env index {n - 1}")
            extra = (n - have,)
            self._P = np.ascontiguousarray(
                np.concatenate([self._P, np.broadcast_to(self._P1, extra + self._P1.shape)]))
            self._S0 = np.ascontiguousarray(
                np.concatenate([self._S0, np.broadcast_to(self._S01, extra + self._S01.shape)]))
            self._S = np.ascontiguousarray(np.concatenate([self._S, self._S0[have:]]))

    def _run(self, obs: NDArray, envs: NDArray[np.int64], starts: NDArray[np.bool_],
             out: NDArray[np.float32], sig: NDArray[np.float64]) -> None:
        self._kernel(obs, envs, starts, self._P, self._S, self._S0, out, sig)
        if self._log:
            hit = np.flatnonzero(envs == 0)
            if len(hit):
                r = int(hit[0])
                if starts[r]:
                    self._rows = []
                self._rows.append(sig[r].copy())

    def act_rows(self, obs: NDArray, envs: NDArray[np.int64], starts: NDArray[np.bool_],
                 out: NDArray[np.float32], sig: NDArray[np.float64]) -> None:
        """One kernel call for the rows ``envs``: actions into ``out`` ``(k, n_act)``, signals into ``sig``.

        The batched episode loop's call: ``obs`` ``(k, width)`` float32 C-contiguous, ``envs``
        int64 and ``starts`` bool ``(k,)``, no checks and no log (the loop records ``sig`` itself).
        """
        self._kernel(obs, envs, starts, self._P, self._S, self._S0, out, sig)

    @property
    def kernel(self) -> Any:
        """The compiled law (controllers of one kernel can share a batch, :meth:`concat`)."""
        return self._kernel

    @property
    def signal_units(self) -> NDArray[np.float64]:
        """Factors from the kernel's signals to SI, ``(n_actuators, n_signals)`` (as :meth:`log` applies)."""
        return self._units_f

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Return ``(action, state)``; ``state`` is passed through (the law state is kept here)."""
        if (episode_start is None and type(observation) is np.ndarray and observation.ndim == 1
                and observation.shape[0] == self._width):  # one env
            self._kernel(observation.reshape(1, self._width), self._env0, self._nostart, self._P, self._S,
                         self._S0, self._out1, self._sig1)
            if self._log:
                self._rows.append(self._sig1[0].copy())
            return self._out1[0].copy(), state
        obs = np.asarray(observation)
        if obs.dtype != np.float32:
            obs = obs.astype(np.float64)
        if obs.shape[-1] != self._width or obs.ndim > 2:
            raise ValueError(
                f"observation of shape {obs.shape} does not fit {self.n_actuators} actuator(s) "
                f"x {layout.N_FIELDS} fields (expected (..., {self._width}) with at most one batch axis)"
            )
        rows = np.ascontiguousarray(obs.reshape(-1, self._width))
        n = rows.shape[0]
        starts = (np.zeros(n, dtype=np.bool_) if episode_start is None
                  else np.ascontiguousarray(np.asarray(episode_start, dtype=np.bool_).reshape(n)))
        self._grow(n)
        out = np.empty((n, self.n_actuators), dtype=np.float32)
        sig = np.empty((n, self.n_actuators, len(self.signals)), dtype=np.float64)
        self._run(rows, np.arange(n, dtype=np.int64), starts, out, sig)
        return (out.reshape(self.n_actuators) if obs.ndim == 1 else out), state

    def predict_rows(
        self, observation: NDArray, envs: NDArray[np.intp], episode_start: NDArray[np.bool_] | None = None
    ) -> NDArray[np.float32]:
        """Advance the law of the envs ``envs`` only, one observation row each (one kernel call).

        Parameters
        ----------
        observation : ndarray
            ``(len(envs), n_actuators * N_FIELDS)`` observations in the layout's scaling.
        envs : ndarray of int
            Env index of each row (distinct; the law state of the other envs is left as it is).
        episode_start : ndarray of bool or None
            Per row: reset that env's law state before the step.

        Returns
        -------
        ndarray
            ``(len(envs), n_actuators)`` float32 actions ``u / u_max`` in ``[-1, 1]``, the numbers
            :meth:`predict` gives for the same observations and law states.
        """
        obs = np.asarray(observation)
        if obs.dtype != np.float32:
            obs = obs.astype(np.float64)
        envs = np.ascontiguousarray(np.asarray(envs, dtype=np.int64).reshape(-1))
        n = len(envs)
        if obs.shape != (n, self._width):
            raise ValueError(f"observation of shape {obs.shape} does not fit {n} env(s) x "
                             f"{self.n_actuators} actuator(s) x {layout.N_FIELDS} fields")
        if n and envs.min() < 0:
            raise ValueError(f"env indices must be >= 0, got {envs.min()}")
        starts = (np.zeros(n, dtype=np.bool_) if episode_start is None
                  else np.ascontiguousarray(np.asarray(episode_start, dtype=np.bool_).reshape(n)))
        if n:
            self._grow(int(envs.max()) + 1)
        out = np.empty((n, self.n_actuators), dtype=np.float32)
        sig = np.empty((n, self.n_actuators, len(self.signals)), dtype=np.float64)
        self._run(np.ascontiguousarray(obs), envs, starts, out, sig)
        return out

    def log(self) -> dict[str, NDArray[np.float64]]:
        """Return the internal signals of the first env, ``{name: (T, n_actuators) array}`` (SI)."""
        arr = (np.stack(self._rows) if self._rows
               else np.zeros((0, self.n_actuators, len(self.signals))))
        arr = arr * self._units_f
        return {k: arr[:, :, i] for i, k in enumerate(self.signals)}
