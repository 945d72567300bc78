"""Fixed-step sub-stepping integrators (numpy reference path).

The control input is held constant over a control period ``dt`` (zero-order hold); the physics
is advanced by ``n_sub`` classical Runge-Kutta (RK4) sub-steps of ``dt / n_sub``. The functions
take any right-hand side ``f(x, *args) -> dx/dt`` that is batched on the leading axes.

Two steppers, both validated against ``scipy.integrate.solve_ivp(method="Radau", rtol=1e-9)`` in
``tests/test_integrate.py`` (1 um in position, 0.1 bar in pressure):

* :func:`dopri_hold`, the **default**: error-controlled Dormand-Prince 5(4) sub-steps inside each
  control period, per batch element. It takes about 1.7 steps per millisecond in the paper's sine
  tracking and as many as the stiffness needs (~70 per millisecond) when a chamber rides on
  ``p_s`` or ``p_r`` with the valve wide open (the 20 mm saturated-step stress case).
* :func:`rk4_hold`, fixed-step RK4 (a simple reference). At :data:`DEFAULT_SUBSTEP` = 2e-5 s it
  meets the bound on sine tracking but NOT on the stress case (223 um, 14 bar in closed loop at
  ``dp_cr`` = 0.1 bar; it needs about 2.5e-6 s there): use it only for smooth, unsaturated runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["DEFAULT_RTOL", "DEFAULT_SUBSTEP", "dopri_hold", "n_substeps", "rk4_hold", "rk4_step"]

#: Fixed RK4 sub-step [s]: within 1 um / 0.1 bar of Radau on sine tracking, not on the stress case.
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


# ---- error-controlled Dormand-Prince 5(4) sub-stepping ------------------------------------------
# Butcher tableau of Dormand & Prince (1980), the scheme of scipy's RK45 and MATLAB's ode45.
_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
#: 5th-order weights (= last row of A, first-same-as-last) minus the embedded 4th-order weights.
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)

#: Default relative tolerance of :func:`dopri_hold` (validated against Radau: 1 um, 0.1 bar).
DEFAULT_RTOL = 1e-6
_SAFETY, _FAC_MIN, _FAC_MAX = 0.9, 0.2, 5.0


def dopri_hold(
    f: RHS,
    x: NDArray[np.float64],
    dt: float,
    h: NDArray[np.float64] | float,
    atol: NDArray[np.float64],
    *args: Any,
    rtol: float = DEFAULT_RTOL,
    h_min: float = 1e-9,
    max_steps: int = 100_000,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Advance ``x`` over one control period ``dt`` [s] with error-controlled Dormand-Prince 5(4).

    Each element of the batch (the leading axes of ``x``) has its own step size and clock, so
    a batch gives bit-for-bit the result of its elements run one by one. Inputs in ``args`` are
    held over the period. The step is accepted when the max-norm of the embedded error estimate,
    scaled by ``atol + rtol |x|`` per component, is at most 1; explicit methods then take small
    steps only where the plant is stiff (a chamber near ``p_s`` or ``p_r`` with the valve open)
    and about one step per millisecond in smooth tracking.

    Parameters
    ----------
    f : callable
        Right-hand side ``f(x, *args) -> dx/dt``, batched on the leading axes.
    x : ndarray, shape (..., n)
        State at the start of the period.
    dt : float
        Control period [s].
    h : float or ndarray, shape (...)
        Initial step size(s) [s], typically the ``h_next`` returned by the previous call.
    atol : ndarray, shape (n,)
        Absolute tolerance per state component (in the state's units).
    *args
        Held inputs passed to ``f``.
    rtol : float
        Relative tolerance.
    h_min : float
        Smallest step [s]; a step this small is accepted whatever its error (never reached
        in the validated cases; it keeps a non-finite state from looping forever).
    max_steps : int
        Safety cap on the number of attempted steps per element.

    Returns
    -------
    x_new : ndarray, shape (..., n)
        State at the end of the period.
    h_next : ndarray, shape (...)
        Proposed step size for the next period [s].
    n_steps : ndarray of int, shape (...)
        Accepted steps taken per element (a cost counter).
    """
    x = np.array(x, dtype=float)
    batch = x.shape[:-1]
    t = np.zeros(batch)
    h = np.minimum(np.broadcast_to(np.asarray(h, dtype=float), batch).copy(), dt)
    n_acc = np.zeros(batch, dtype=np.int64)
    atol = np.asarray(atol, dtype=float)
    k = [None] * 7
    for _ in range(max_steps):
        active = t < dt * (1.0 - 1e-12)
        if not active.any():
            break
        hs = np.where(active, np.minimum(h, dt - t), 0.0)
        hcol = hs[..., None]
        k[0] = f(x, *args)
        for i in range(1, 7):
            xi = x + hcol * sum(a * k[j] for j, a in enumerate(_A[i]) if a != 0.0)
            k[i] = f(xi, *args)
        x5 = x + hcol * sum(a * k[j] for j, a in enumerate(_A[6]) if a != 0.0)
        err_vec = hcol * sum(e * k[j] for j, e in enumerate(_E) if e != 0.0)
        scale = atol + rtol * np.maximum(np.abs(x), np.abs(x5))
        with np.errstate(invalid="ignore"):
            err = np.max(np.abs(err_vec) / scale, axis=-1)
        err = np.where(np.isfinite(err), err, np.inf)
        accept = active & ((err <= 1.0) | (hs <= h_min))
        x = np.where(accept[..., None], x5, x)
        t = np.where(accept, t + hs, t)
        n_acc += accept
        with np.errstate(divide="ignore"):
            fac = np.clip(_SAFETY * np.power(np.maximum(err, 1e-10), -0.2), _FAC_MIN, _FAC_MAX)
        fac = np.where(accept, fac, np.minimum(fac, 1.0))
        h_prop = np.maximum(hs * fac, h_min)
        # a step cut short by the end of the period keeps the larger earlier proposal
        h_prop = np.where(accept & (hs < h), np.maximum(h_prop, h), h_prop)
        h = np.where(active, h_prop, h)
    return x, np.minimum(h, dt), n_acc
