"""The physics stage's plants and stepping settings, for a batch of envs.

The step kernel (:mod:`ehagym.envs._kernels`) advances each env's plant by a control period with
the compiled kernels of :mod:`ehagym.physics.eha_kernels` and :mod:`ehagym.physics.arm_kernels`
(the one implementation of the equations; with ``NUMBA_DISABLE_JIT=1`` they run as Python and
give the same trajectories). :class:`Stepper` holds what that stage reads: every env's packed
parameter row (so a batch may mix randomized plants), the control period and the ``integrator``:
``"adaptive"`` (default) error-controlled RODAS4 at ``integrate.DEFAULT_TOL`` (within 1 um /
0.1 bar of Radau on the stress cases), or ``"rk4"``, ``n_sub`` fixed RK4 sub-steps of at most
``integrate.DEFAULT_SUBSTEP`` (accurate only in smooth, unsaturated tracking).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ehagym.physics import integrate
from ehagym.physics.coupled import pack_arm
from ehagym.physics.effects import PlantEffects
from ehagym.physics.integrate import BACKENDS, INTEGRATORS
from ehagym.physics.params import pack

__all__ = ["Stepper"]

Array = NDArray[np.float64]
Plant = Literal["eha", "arm"]


class Stepper:
    """The plants and stepping settings of a batch of envs (see the module docstring).

    Parameters
    ----------
    plant : {"eha", "arm"}
        Which plant.
    dt : float
        Control period [s].
    n_sub : int
        RK4 sub-steps per control period.
    backend : {"numba"}
        Physics path: the compiled kernels.
    integrator : {"adaptive", "rk4"}
        Error-controlled (default) or fixed-step RK4 sub-stepping.
    effects : PlantEffects or None
        The arm's bench effects, packed with every plant (``None``: none).
    """

    def __init__(
        self, plant: Plant, dt: float, n_sub: int, backend: str = "numba", integrator: str = "adaptive",
        effects: PlantEffects | None = None,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(
                f"backend must be one of {BACKENDS} (the compiled kernels; set NUMBA_DISABLE_JIT=1 "
                f"to run them as Python), got {backend!r}"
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
        if effects is not None and plant != "arm":
            raise ValueError("the plant's bench effects are modelled for the arm only")
        self.effects = effects
        self._params: list[Any] = []
        self._packed: Array | None = None

    # ---- parameters ----------------------------------------------------------------------------
    def set_params(self, params: Sequence[Any]) -> None:
        """Set the per-env plant parameters (``EHAParams`` or ``ArmPlantParams``), one per env."""
        self._params = list(params)
        self._packed = np.ascontiguousarray(np.stack([self._pack(p) for p in self._params]))

    def update_params(self, changed: dict[int, Any]) -> None:
        """Replace the parameters of some envs (``{env index: params}``; an autoreset drew new plants)."""
        assert self._packed is not None
        for i, p in changed.items():
            self._params[i] = p
            self._packed[i] = self._pack(p)

    def _pack(self, p: Any) -> Array:
        return pack(p) if self.plant == "eha" else pack_arm(p, self.effects)
