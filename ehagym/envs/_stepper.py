"""The one place where the environments advance the physics by a control period.

Both environments (single and vectorized) call :meth:`Stepper.step` with a batch of states
``x (N, n_state)``, held valve voltages ``u (N, n_actuators)`` [V] and held external loads
``load (N, n_load)`` [N]. Two backends compute the same equations:

``"numpy"``
    The reference path over :func:`ehagym.physics.eha.derivative` (single EHA) or
    :func:`ehagym.physics.coupled.derivative` (arm), inputs held over the period, with the
    ``integrator``: ``"adaptive"`` (default) :func:`ehagym.physics.integrate.dopri_hold`
    (error-controlled Dormand-Prince 5(4), per-env step sizes carried from one period to the next,
    tolerances :data:`ATOL` and ``integrate.DEFAULT_RTOL``; validated against Radau on the stress
    case) or ``"rk4"`` :func:`ehagym.physics.integrate.rk4_hold` (``n_sub`` fixed sub-steps of at
    most ``DEFAULT_SUBSTEP``; accurate only in smooth, unsaturated tracking). Per-env plant
    parameters of a batch are *stacked*: every parameter (and derived quantity) that differs
    between envs becomes an array of shape ``(N,)`` that broadcasts against ``x[..., i]``, so one
    call serves the whole batch with the very same physics functions.
``"numba"``
    The compiled mirror :mod:`ehagym.physics.fast` (optional extra ``fast``): ``"adaptive"`` is its
    error-controlled RODAS4 at ``fast.DEFAULT_TOL``, ``"rk4"`` the same fixed RK4 as numpy. Raises
    :class:`ImportError` when it is unavailable or lacks the kernel for this plant.
``"auto"`` (default)
    ``"numba"`` when available for this plant, else ``"numpy"``.

Floating-point warnings inside the physics are silenced here (a diverging state is detected by
the caller as a non-finite state and ends the episode).
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ehagym.physics import integrate

__all__ = ["ATOL", "BACKENDS", "INTEGRATORS", "Stepper", "stack_params"]

#: Accepted values of the environments' ``integrator`` argument.
INTEGRATORS = ("adaptive", "rk4")
#: Absolute tolerances of the adaptive numpy integrator per state component. Single EHA
#: ``[y, y', p_a, p_b, x_v]``: ``[1e-9 m, 1e-7 m/s, 10 Pa, 10 Pa, 1e-9 m]`` (the validated values
#: of ``integrate.dopri_hold``); arm: the same pressures and spools, the joint angle and rate
#: tolerances ``2e-8 rad`` and ``2e-6 rad/s`` (1e-9 m and 1e-7 m/s through the ~45 mm moment arm).
ATOL = {
    "eha": np.array([1e-9, 1e-7, 10.0, 10.0, 1e-9]),
    "arm": np.array([2e-8, 2e-8, 2e-6, 2e-6, 10.0, 10.0, 1e-9, 10.0, 10.0, 1e-9]),
}

Array = NDArray[np.float64]
Plant = Literal["eha", "arm"]
#: Accepted values of the environments' ``backend`` argument.
BACKENDS = ("auto", "numpy", "numba")


def _is_dc(obj: Any) -> bool:
    return dataclasses.is_dataclass(obj) and not isinstance(obj, type)


def _stack_values(values: list[Any]) -> Any:
    first = values[0]
    if all(v == first for v in values[1:]):
        return first
    if _is_dc(first):
        return stack_params(values)
    if isinstance(first, tuple):
        return tuple(_stack_values([v[j] for v in values]) for j in range(len(first)))
    return np.asarray(values, dtype=float)


def stack_params(params: Sequence[Any]) -> Any:
    """One parameter object for a batch of per-env parameter dataclasses.

    Returns the first element itself when all are equal; otherwise a namespace with the same
    attribute names (fields and ``@property`` values, recursively for nested parameter
    dataclasses) where a value that differs between envs is an array of shape ``(N,)``.
    """
    params = list(params)
    first = params[0]
    if all(p == first for p in params[1:]):
        return first
    cls = type(first)
    ns: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        ns[f.name] = _stack_values([getattr(p, f.name) for p in params])
    for name in dir(cls):
        if isinstance(getattr(cls, name, None), property):
            ns[name] = _stack_values([getattr(p, name) for p in params])
    return types.SimpleNamespace(**ns)


class Stepper:
    """Advance a batch of plants by one control period (see the module docstring).

    Parameters
    ----------
    plant : {"eha", "arm"}
        Which plant.
    dt : float
        Control period [s].
    n_sub : int
        RK4 sub-steps per control period.
    backend : {"auto", "numpy", "numba"}
        Physics path.
    integrator : {"adaptive", "rk4"}
        Error-controlled (default) or fixed-step RK4 sub-stepping.
    """

    def __init__(
        self, plant: Plant, dt: float, n_sub: int, backend: str = "auto", integrator: str = "adaptive"
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        self.integrator = integrator
        self._h: Array = np.zeros(0)
        if plant not in ("eha", "arm"):
            raise ValueError(f"plant must be 'eha' or 'arm', got {plant!r}")
        self.plant = plant
        self.dt = float(dt)
        self.n_sub = int(n_sub)
        self._fast: Any = None
        if backend in ("auto", "numba"):
            self._fast = self._load_fast(strict=backend == "numba")
        self.backend = "numba" if self._fast is not None else "numpy"
        self._params: list[Any] = []
        self._stacked: Any = None
        self._packed: Array | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_fast"] = None  # a module: re-imported on unpickling
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self.backend == "numba":
            self._fast = self._load_fast(strict=True)

    def _load_fast(self, strict: bool) -> Any:
        try:
            from ehagym.physics import fast
        except ImportError as err:  # pragma: no cover - fast.py is part of the package
            if strict:
                raise ImportError(f"backend='numba': cannot import ehagym.physics.fast ({err})") from err
            return None
        if not getattr(fast, "AVAILABLE", False):
            if strict:
                fast.require()
            return None
        needed = (
            ("eha_step", "eha_step_batch", "pack")
            if self.plant == "eha"
            else ("arm_step", "arm_step_batch", "pack_arm")
        )
        if self.integrator == "adaptive":
            needed = needed + ("DEFAULT_TOL",)
        missing = [n for n in needed if not hasattr(fast, n)]
        if missing:
            if strict:
                raise ImportError(
                    f"backend='numba': ehagym.physics.fast has no {missing} for the {self.plant} plant"
                )
            return None
        return fast

    # ---- parameters ----------------------------------------------------------------------------
    def set_params(self, params: Sequence[Any]) -> None:
        """Set the per-env plant parameters (``EHAParams`` or ``ArmPlantParams``), one per env."""
        self._params = list(params)
        if len(self._h) != len(self._params):
            self._h = np.full(len(self._params), self.dt / self.n_sub)
        self._refresh()

    def reset_envs(self, envs: Sequence[int]) -> None:
        """Forget the carried step size of envs that start a new episode."""
        if len(self._h):
            self._h[list(envs)] = self.dt / self.n_sub

    def update_params(self, changed: dict[int, Any]) -> None:
        """Replace the parameters of some envs (``{env index: params}``; an autoreset drew new plants)."""
        restack = False
        for i, p in changed.items():
            if self._params[i] != p:
                restack = True
            self._params[i] = p
            if self._fast is not None and self._packed is not None:
                self._packed[i] = self._pack(p)
        if restack:
            self._stacked = stack_params(self._params)

    def _pack(self, p: Any) -> Array:
        return self._fast.pack(p) if self.plant == "eha" else self._fast.pack_arm(p)

    def _refresh(self) -> None:
        self._stacked = stack_params(self._params)
        if self._fast is not None:
            self._packed = np.ascontiguousarray(np.stack([self._pack(p) for p in self._params]))

    # ---- physics -------------------------------------------------------------------------------
    def step(self, x: Array, u: Array, load: Array) -> Array:
        """States after one control period.

        Parameters
        ----------
        x : ndarray, shape (N, n_state)
            States (SI, see the plant modules).
        u : ndarray, shape (N, n_actuators)
            Valve voltages [V], held.
        load : ndarray, shape (N, n_load)
            External load [N], held: ``F_L`` (n_load = 1) for the single EHA, the world-frame tip
            force ``(f_x, f_y)`` for the arm.

        Returns
        -------
        ndarray, shape (N, n_state)
        """
        if self._fast is not None:  # compiled kernels: no numpy floating-point warnings to silence
            return self._step_fast(x, u, load)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            if self.plant == "eha":
                from ehagym.physics import eha

                f, args = eha.derivative, (u[:, 0], load[:, 0], self._stacked)
            else:
                from ehagym.physics import coupled

                f, args = coupled.derivative, (u, load, self._stacked)
            if self.integrator == "rk4":
                return integrate.rk4_hold(f, x, self.dt, self.n_sub, *args)
            x_new, h_next, _ = integrate.dopri_hold(f, x, self.dt, self._h, ATOL[self.plant], *args)
            self._h = np.where(np.isfinite(h_next) & (h_next > 0.0), h_next, self.dt / self.n_sub)
            return x_new

    def step_single(self, x: Array, u: Array, load: Array) -> Array:
        """:meth:`step` of one env: ``x (n_state,)``, ``u (n_act,)``, ``load (n_load,)`` -> ``(n_state,)``."""
        f = self._fast
        if f is None:
            return self.step(x[None], u[None], load[None])[0]
        P = self._packed
        assert P is not None
        tol = float(f.DEFAULT_TOL) if self.integrator == "adaptive" else 0.0
        x = np.ascontiguousarray(x, dtype=float)
        if self.plant == "eha":
            return f.eha_step(x, float(u[0]), float(load[0]), P[0], self.dt, self.n_sub, tol)
        if not (u.flags.c_contiguous and u.dtype == np.float64):
            u = np.ascontiguousarray(u, dtype=float)
        if not (load.flags.c_contiguous and load.dtype == np.float64):
            load = np.ascontiguousarray(load, dtype=float)
        return f.arm_step(x, u, load, P[0], self.dt, self.n_sub, tol)

    def _step_fast(self, x: Array, u: Array, load: Array) -> Array:
        f = self._fast
        P = self._packed
        assert P is not None
        tol = float(f.DEFAULT_TOL) if self.integrator == "adaptive" else 0.0
        dt, n_sub = self.dt, self.n_sub
        x = np.ascontiguousarray(x, dtype=float)
        if self.plant == "eha":
            if x.shape[0] == 1:
                return f.eha_step(x[0], float(u[0, 0]), float(load[0, 0]), P[0], dt, n_sub, tol)[None]
            u1 = np.ascontiguousarray(u[:, 0])
            return f.eha_step_batch(x, u1, np.ascontiguousarray(load[:, 0]), P, dt, n_sub, tol)
        u = np.ascontiguousarray(u, dtype=float)
        load = np.ascontiguousarray(load, dtype=float)
        if x.shape[0] == 1:
            return f.arm_step(x[0], u[0], load[0], P[0], dt, n_sub, tol)[None]
        return f.arm_step_batch(x, u, load, P, dt, n_sub, tol)


def default_n_sub(dt: float, substep: float | None = None) -> int:
    """Return the sub-steps per control period ``dt`` [s] (largest sub-step: ``DEFAULT_SUBSTEP``)."""
    return integrate.n_substeps(dt, integrate.DEFAULT_SUBSTEP if substep is None else substep)
