"""The one place where the environments advance the physics by a control period.

Both environments (single and vectorized) call :meth:`Stepper.step` with a batch of states
``x (N, n_state)``, held valve voltages ``u (N, n_actuators)`` [V] and held external loads
``load (N, n_load)`` [N]. The physics is the compiled kernels of
:mod:`ehagym.physics.eha_kernels` and :mod:`ehagym.physics.arm_kernels` (the one implementation
of the equations; with ``NUMBA_DISABLE_JIT=1`` they run as Python and give the same
trajectories), with the ``integrator``: ``"adaptive"`` (default) error-controlled RODAS4 at
``integrate.DEFAULT_TOL`` (within 1 um / 0.1 bar of Radau on the stress cases), or ``"rk4"``,
``n_sub`` fixed RK4 sub-steps of at most ``integrate.DEFAULT_SUBSTEP`` (accurate only in smooth,
unsaturated tracking). Every env of a batch has its own packed parameter row, so a batch may mix
randomized plants.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ehagym.physics import arm_kernels, eha_kernels, integrate
from ehagym.physics.coupled import pack_arm
from ehagym.physics.integrate import BACKENDS, INTEGRATORS
from ehagym.physics.params import pack

__all__ = ["Stepper"]

Array = NDArray[np.float64]
Plant = Literal["eha", "arm"]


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
    backend : {"auto", "numba"}
        Physics path (both: the compiled kernels).
    integrator : {"adaptive", "rk4"}
        Error-controlled (default) or fixed-step RK4 sub-stepping.
    """

    def __init__(
        self, plant: Plant, dt: float, n_sub: int, backend: str = "auto", integrator: str = "adaptive"
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(
                f"backend must be one of {BACKENDS} (both name the compiled kernels; set "
                f"NUMBA_DISABLE_JIT=1 to run them as Python), got {backend!r}"
            )
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        if plant not in ("eha", "arm"):
            raise ValueError(f"plant must be 'eha' or 'arm', got {plant!r}")
        self.integrator = integrator
        self.plant = plant
        self.dt = float(dt)
        self.n_sub = int(n_sub)
        self.backend = "numba"
        self.tol = float(integrate.DEFAULT_TOL) if integrator == "adaptive" else 0.0
        self._params: list[Any] = []
        self._packed: Array | None = None

    # ---- parameters ----------------------------------------------------------------------------
    def set_params(self, params: Sequence[Any]) -> None:
        """Set the per-env plant parameters (``EHAParams`` or ``ArmPlantParams``), one per env."""
        self._params = list(params)
        self._packed = np.ascontiguousarray(np.stack([self._pack(p) for p in self._params]))

    def reset_envs(self, envs: Sequence[int]) -> None:
        """Envs that start a new episode (the kernels carry no state between periods)."""

    def update_params(self, changed: dict[int, Any]) -> None:
        """Replace the parameters of some envs (``{env index: params}``; an autoreset drew new plants)."""
        assert self._packed is not None
        for i, p in changed.items():
            self._params[i] = p
            self._packed[i] = self._pack(p)

    def _pack(self, p: Any) -> Array:
        return pack(p) if self.plant == "eha" else pack_arm(p)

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
        P = self._packed
        assert P is not None
        tol, dt, n_sub = self.tol, self.dt, self.n_sub
        x = np.ascontiguousarray(x, dtype=float)
        if self.plant == "eha":
            if x.shape[0] == 1:
                u0, f0 = float(u[0, 0]), float(load[0, 0])
                return eha_kernels.eha_step(x[0], u0, f0, P[0], dt, n_sub, tol)[None]
            u1 = np.ascontiguousarray(u[:, 0])
            return eha_kernels.eha_step_batch(x, u1, np.ascontiguousarray(load[:, 0]), P, dt, n_sub, tol)
        u = np.ascontiguousarray(u, dtype=float)
        load = np.ascontiguousarray(load, dtype=float)
        if x.shape[0] == 1:
            return arm_kernels.arm_step(x[0], u[0], load[0], P[0], dt, n_sub, tol)[None]
        return arm_kernels.arm_step_batch(x, u, load, P, dt, n_sub, tol)

