"""The one place where the environments advance the physics by a control period.

Both environments (single and vectorized) call :meth:`Stepper.step` with a batch of states
``x (N, n_state)``, held valve voltages ``u (N, n_actuators)`` [V] and held external loads
``load (N, n_load)`` [N]. Two backends compute the same equations:

``"numpy"``
    The reference path: :func:`ehagym.physics.integrate.rk4_hold` over
    :func:`ehagym.physics.eha.derivative` (single EHA) or :func:`ehagym.physics.coupled.derivative`
    (arm), ``n_sub`` RK4 sub-steps with the inputs held. Per-env plant parameters of a batch are
    *stacked*: every parameter (and derived quantity) that differs between envs becomes an array
    of shape ``(N,)`` that broadcasts against ``x[..., i]``, so one call serves the whole batch
    with the very same physics functions.
``"numba"``
    The compiled mirror :mod:`ehagym.physics.fast` (optional extra ``fast``); raises
    :class:`ImportError` when it is unavailable or lacks the kernel for this plant.
``"auto"`` (default)
    ``"numba"`` when available for this plant, else ``"numpy"``.

Floating-point warnings inside the physics are silenced here (a diverging state is detected by
the caller as a non-finite state and ends the episode).
"""

from __future__ import annotations

import dataclasses
import os
import types
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ehagym.physics import integrate

__all__ = ["BACKENDS", "Stepper", "stack_params"]

# numba's OpenMP threading layer spins its workers by default ("active" waiting): on a loaded
# machine (more busy threads than cores) every parallel batch call then costs a scheduler time
# slice (~20 ms measured on 2 cores). Passive waiting costs nothing when the cores are free. It
# must be set before the OpenMP runtime starts (the first parallel call); a user's setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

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
    """

    def __init__(self, plant: Plant, dt: float, n_sub: int, backend: str = "auto") -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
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
        self._refresh()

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
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            if self._fast is not None:
                return self._step_fast(x, u, load)
            if self.plant == "eha":
                from ehagym.physics import eha

                return integrate.rk4_hold(
                    eha.derivative, x, self.dt, self.n_sub, u[:, 0], load[:, 0], self._stacked
                )
            from ehagym.physics import coupled

            return integrate.rk4_hold(coupled.derivative, x, self.dt, self.n_sub, u, load, self._stacked)

    def _step_fast(self, x: Array, u: Array, load: Array) -> Array:
        f = self._fast
        P = self._packed
        assert P is not None
        x = np.ascontiguousarray(x, dtype=float)
        if self.plant == "eha":
            if x.shape[0] == 1:
                return f.eha_step(x[0], float(u[0, 0]), float(load[0, 0]), P[0], self.dt, self.n_sub)[None]
            return f.eha_step_batch(
                x, np.ascontiguousarray(u[:, 0]), np.ascontiguousarray(load[:, 0]), P, self.dt, self.n_sub
            )
        u = np.ascontiguousarray(u, dtype=float)
        load = np.ascontiguousarray(load, dtype=float)
        if x.shape[0] == 1:
            return f.arm_step(x[0], u[0], load[0], P[0], self.dt, self.n_sub)[None]
        return f.arm_step_batch(x, u, load, P, self.dt, self.n_sub)


def default_n_sub(dt: float, substep: float | None = None) -> int:
    """Return the sub-steps per control period ``dt`` [s] (largest sub-step: ``DEFAULT_SUBSTEP``)."""
    return integrate.n_substeps(dt, integrate.DEFAULT_SUBSTEP if substep is None else substep)
