"""Fixed-step sub-stepping integrators (numpy reference path).

The control input is held constant over a control period ``dt`` (zero-order hold); the physics
is advanced by ``n_sub`` classical Runge-Kutta (RK4) sub-steps of ``dt / n_sub``. The functions
take any right-hand side ``f(x, *args) -> dx/dt`` that is batched on the leading axes.

The default sub-step of the environments, :data:`DEFAULT_SUBSTEP`, is the one validated against
``scipy.integrate.solve_ivp(method="Radau", rtol=1e-9)`` in ``tests/test_integrate.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["DEFAULT_SUBSTEP", "n_substeps", "rk4_step", "rk4_hold"]

#: Default physics sub-step [s] (validated against Radau: 1 um, 0.1 bar).
DEFAULT_SUBSTEP = 2e-5

RHS = Callable[..., NDArray[np.float64]]


def n_substeps(dt: float, max_substep: float = DEFAULT_SUBSTEP) -> int:
    """Smallest number of equal sub-steps of a control period ``dt`` [s] not exceeding ``max_substep``."""
    if not (dt > 0.0 and max_substep > 0.0):
        raise ValueError(f"dt and max_substep must be > 0 (got dt={dt}, max_substep={max_substep})")
    return max(1, int(np.ceil(dt / max_substep - 1e-9)))


def rk4_step(f: RHS, x: NDArray[np.float64], h: float, *args: Any) -> NDArray[np.float64]:
    """One classical RK4 step of size ``h`` [s] for ``dx/dt = f(x, *args)``."""
    k1 = f(x, *args)
    k2 = f(x + 0.5 * h * k1, *args)
    k3 = f(x + 0.5 * h * k2, *args)
    k4 = f(x + h * k3, *args)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_hold(f: RHS, x: NDArray[np.float64], dt: float, n_sub: int, *args: Any) -> NDArray[np.float64]:
    """Advance ``x`` by one control period ``dt`` [s] with ``n_sub`` RK4 sub-steps, inputs held."""
    h = dt / n_sub
    x = np.asarray(x, dtype=float)
    for _ in range(n_sub):
        x = rk4_step(f, x, h, *args)
    return x
