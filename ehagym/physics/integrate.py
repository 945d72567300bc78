"""Sub-stepping settings of the integrators.

The integrators themselves are compiled kernels in :mod:`ehagym.physics.fast` (one family, one
code path): error-controlled RODAS4 (``tol > 0``, the environments' ``integrator="adaptive"``,
the default, within 1 um / 0.1 bar of Radau on the stress cases) and classical RK4 with ``n_sub``
fixed sub-steps per control period (``tol == 0``, ``integrator="rk4"``). The control input is
held constant over a control period ``dt`` (zero-order hold).

At :data:`DEFAULT_SUBSTEP` = 2e-5 s RK4 meets the 1 um / 0.1 bar bound on sine tracking but NOT on
the stress case (223 um, 14 bar in closed loop at ``dp_cr`` = 0.1 bar; it needs about 2.5e-6 s
there): use it only for smooth, unsaturated runs. For RODAS4, ``dt / n_sub`` is the first trial
step of each control period.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BACKENDS", "DEFAULT_SUBSTEP", "INTEGRATORS", "default_n_sub", "n_substeps"]

#: Accepted values of the environments' ``integrator`` argument.
INTEGRATORS = ("adaptive", "rk4")
#: Accepted values of the environments' ``backend`` argument: both name the compiled kernels
#: (``"auto"`` is the default spelling, ``"numba"`` the explicit one).
BACKENDS = ("auto", "numba")

#: Fixed RK4 sub-step [s]: within 1 um / 0.1 bar of Radau on sine tracking, not on the stress case.
DEFAULT_SUBSTEP = 2e-5


def n_substeps(dt: float, max_substep: float = DEFAULT_SUBSTEP) -> int:
    """Smallest number of equal sub-steps of a control period ``dt`` [s] not exceeding ``max_substep``."""
    if not (dt > 0.0 and max_substep > 0.0):
        raise ValueError(f"dt and max_substep must be > 0 (got dt={dt}, max_substep={max_substep})")
    return max(1, int(np.ceil(dt / max_substep - 1e-9)))


def default_n_sub(dt: float, substep: float | None = None) -> int:
    """Return the sub-steps per control period ``dt`` [s] (largest sub-step: ``DEFAULT_SUBSTEP``)."""
    return n_substeps(dt, DEFAULT_SUBSTEP if substep is None else substep)
