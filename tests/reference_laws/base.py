"""The Python per-actuator controller base and its per-env wrapper: the reference the kernels match.

``ActuatorController.compute`` takes the measurements of one actuator as Python floats (SI) and
returns the valve voltage; :class:`MultiActuatorController` keeps one instance per actuator and
env. :func:`build_reference` builds a named controller of :data:`agents.base.REGISTRY` on these
classes, with the same config resolution as :func:`agents.base.build_controller`.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.base import _lookup, load_config
from ehagym.envs import layout
from ehagym.physics.params import EHAParams

Meas = list[float]

#: the reference law of each compiled controller class
LAWS: dict[str, tuple[str, str]] = {
    "PIController": ("reference_laws.pi", "PIController"),
    "QLFDOBController": ("reference_laws.qlf_dob", "QLFDOBController"),
    "BLFDSCController": ("reference_laws.blf_dsc", "BLFDSCController"),
}


class ActuatorController:
    """Base class of a single-actuator analytic controller.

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
        Record the internal signals every step (see :meth:`log`).
    """

    #: names of the internal signals recorded each step
    signals: tuple[str, ...] = ()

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
        self.reset()

    def reset(self) -> None:
        """Reset the internal state and clear the log."""
        self._rows: list[tuple[float, ...]] = []

    def compute(self, m: Meas) -> float:
        """Valve voltage [V] for the measured signals ``m`` (SI floats, layout order)."""
        raise NotImplementedError

    def _record(self, values: tuple[float, ...]) -> None:
        """Append one step's signals, in the order of :attr:`signals`."""
        if self.log_signals:
            self._rows.append(values)

    def _units(self) -> dict[str, float]:
        """Factors from the controller's units to SI of the logged signals (default: all 1)."""
        return {}

    def log(self) -> dict[str, NDArray[np.float64]]:
        """Per-step internal signals recorded since the last reset, SI, ``{name: (T,) array}``."""
        f = self._units()
        arr = np.asarray(self._rows, dtype=float).reshape(len(self._rows), len(self.signals))
        return {k: arr[:, i] * f.get(k, 1.0) for i, k in enumerate(self.signals)}


class MultiActuatorController:
    """One :class:`ActuatorController` per actuator behind the :class:`Controller` protocol.

    ``predict`` accepts one flat observation ``(n_actuators * N_FIELDS,)`` or a batch
    ``(n_envs, n_actuators * N_FIELDS)``; each env of a batch gets its own controller copies
    (created on first use), and ``episode_start[i]`` resets env ``i``'s controllers.
    The action is ``u / u_max`` clipped to ``[-1, 1]``, float32, of the observation's batch shape.
    """

    def __init__(self, actuators: Sequence[ActuatorController], name: str = "") -> None:
        self.name = name
        self._proto = [copy.deepcopy(a) for a in actuators]
        self.n_actuators = len(actuators)
        self._sets: list[list[ActuatorController]] = [list(actuators)]
        self._u_max = [a.params.u_max for a in actuators]
        self._scale = layout.SCALE.tolist()

    @property
    def actuators(self) -> list[ActuatorController]:
        """The controllers of the first (or only) env."""
        return self._sets[0]

    def reset(self) -> None:
        """Reset every controller of every env."""
        for s in self._sets:
            for a in s:
                a.reset()

    def _controllers(self, i: int) -> list[ActuatorController]:
        while len(self._sets) <= i:
            s = [copy.deepcopy(a) for a in self._proto]
            for a in s:
                a.reset()
            self._sets.append(s)
        return self._sets[i]

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Return ``(action, state)``; ``state`` is passed through (the controllers keep their own)."""
        nf = layout.N_FIELDS
        if (episode_start is None and isinstance(observation, np.ndarray) and observation.ndim == 1
                and observation.shape[0] == self.n_actuators * nf):  # fast path: one env
            row = observation.tolist()
            sc = self._scale
            act = []
            for j, c in enumerate(self._sets[0]):
                u = c.compute([v * f for v, f in zip(row[j * nf:(j + 1) * nf], sc, strict=True)])
                u /= self._u_max[j]
                act.append(1.0 if u > 1.0 else (-1.0 if u < -1.0 else u))
            return np.array(act, dtype=np.float32), state
        obs = np.asarray(observation, dtype=np.float64)
        width = self.n_actuators * nf
        if obs.shape[-1] != width or obs.ndim > 2:
            raise ValueError(
                f"observation of shape {obs.shape} does not fit {self.n_actuators} actuator(s) "
                f"x {nf} fields (expected (..., {width}) with at most one batch axis)"
            )
        rows = obs.reshape(-1, width).tolist()
        starts = None if episode_start is None else np.asarray(episode_start, dtype=bool).reshape(-1)
        sc = self._scale
        out = np.empty((len(rows), self.n_actuators), dtype=np.float32)
        for i, row in enumerate(rows):
            ctrls = self._controllers(i)
            if starts is not None and starts[i]:
                for c in ctrls:
                    c.reset()
            for j, c in enumerate(ctrls):
                base = j * nf
                m = [row[base + k] * sc[k] for k in range(nf)]
                u = c.compute(m) / self._u_max[j]
                out[i, j] = 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)
        return (out.reshape(self.n_actuators) if obs.ndim == 1 else out), state

    def predict_rows(
        self, observation: NDArray, envs: NDArray[np.intp], episode_start: NDArray[np.bool_] | None = None
    ) -> NDArray[np.float32]:
        """Advance the controllers of the envs ``envs`` only, one observation row each.

        Parameters
        ----------
        observation : ndarray
            ``(len(envs), n_actuators * N_FIELDS)`` observations in the layout's scaling.
        envs : ndarray of int
            Env index of each row (the controller copies of the other envs are left as they are).
        episode_start : ndarray of bool or None
            Per row: reset that env's controllers before the step.

        Returns
        -------
        ndarray
            ``(len(envs), n_actuators)`` float32 actions ``u / u_max`` in ``[-1, 1]``, the numbers
            :meth:`predict` gives for the same observations and controller states.
        """
        nf = layout.N_FIELDS
        obs = np.asarray(observation, dtype=np.float64)
        width = self.n_actuators * nf
        envs = np.asarray(envs, dtype=np.intp).reshape(-1)
        if obs.shape != (len(envs), width):
            raise ValueError(f"observation of shape {obs.shape} does not fit {len(envs)} env(s) x "
                             f"{self.n_actuators} actuator(s) x {nf} fields")
        rows = obs.tolist()
        sc = self._scale
        out = np.empty((len(rows), self.n_actuators), dtype=np.float32)
        starts = None if episode_start is None else np.asarray(episode_start, dtype=bool).reshape(-1)
        for r, (i, row) in enumerate(zip(envs.tolist(), rows, strict=True)):
            ctrls = self._controllers(i)
            if starts is not None and starts[r]:
                for c in ctrls:
                    c.reset()
            for j, c in enumerate(ctrls):
                base = j * nf
                u = c.compute([row[base + k] * sc[k] for k in range(nf)]) / self._u_max[j]
                out[r, j] = 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)
        return out

    def log(self) -> dict[str, NDArray[np.float64]]:
        """Return the internal signals of the first env, ``{name: (T, n_actuators) array}``."""
        logs = [a.log() for a in self.actuators]
        keys = logs[0].keys()
        n = min((len(v) for lg in logs for v in lg.values()), default=0)
        return {k: np.stack([lg[k][:n] for lg in logs], axis=-1) for k in keys}


def build_reference(name, params, dt, config=None, k_c1=None, x3bar_bounds=None, log_signals=True,
                    env_id=None) -> MultiActuatorController:
    """The reference (Python) controller ``name``: arguments as :func:`agents.base.build_controller`."""
    import importlib

    cls, cfg_cls, default_file = _lookup(name)
    mod, cname = LAWS[cls.__name__]
    ref_cls = getattr(importlib.import_module(mod), cname)
    cfgs = load_config(cfg_cls, config, default_file, env_id)
    n = len(params)
    kc = [None] * n if k_c1 is None else list(np.broadcast_to(np.asarray(k_c1, dtype=float), (n,)))
    if x3bar_bounds is None:
        xb: list[Any] = [None] * n
    else:
        arr = np.asarray(x3bar_bounds, dtype=float)
        xb = [tuple(r) for r in np.broadcast_to(arr, (n, 2))]
    acts = [ref_cls(p, dt, cfgs[i + 1] if i + 1 < len(cfgs) else cfgs[0], k_c1=kc[i], x3bar_bounds=xb[i],
                    log_signals=log_signals) for i, p in enumerate(params)]
    return MultiActuatorController(acts, name=name)


def make_reference(name, env, config=None, log_signals=True) -> MultiActuatorController:
    """The reference controller ``name`` for ``env`` (as :func:`agents.base.make_controller`)."""
    u = env.unwrapped
    spec = getattr(env, "spec", None) or getattr(u, "spec", None)
    return build_reference(name, list(u.nominal_actuator_params), float(u.dt), config,
                           k_c1=getattr(u, "k_c1", None), x3bar_bounds=getattr(u, "x3bar_bounds", None),
                           log_signals=log_signals, env_id=getattr(spec, "id", None))
