"""The coupled arm's public kernels: right-hand side, Jacobian and stepping, with or without effects.

The equations and the period kernel are :mod:`ehagym.physics.arm_equations` (the rigid body, the
mounts, each cylinder's hydraulics of eq. (2)-(5), RK4 or error-controlled RODAS4 over a control
period); the kernel with the bench effects is :mod:`ehagym.physics.arm_fx_kernels`. These
wrappers read the packed plant's effects flags and call the one or the other, so a plant without
effects never compiles the effects' kernel.

The packed vector (:data:`N_PARAMS_ARM` entries, :func:`ehagym.physics.coupled.pack_arm`) holds
both actuators, the arm's constants, then the effects block. Kernels (state ``x = [q1, q2, q1',
q2', p_a1, p_b1, x_v1, p_a2, p_b2, x_v2]``, then the effects' states):
``arm_rhs(x (N, n), u (N, 2), f_tip (N, 2), P (N, N_PARAMS_ARM))``, ``arm_jac(x, u, f_tip, P)``,
``arm_step(x, u (2,), f_tip (2,), P, dt, n_sub, tol=0.0)``, ``arm_step_batch(...)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ehagym.physics import arm_fx_kernels
from ehagym.physics import effect_kernels as _fx
from ehagym.physics.arm_equations import (
    ARM_HYD_ERR_SCALE,
    N_PARAMS_ARM,
    _arm_batch_parallel,
    _arm_batch_serial,
    _arm_one,
    _arm_step,
)
from ehagym.physics.jit import PARALLEL_MIN

__all__ = [
    "ARM_HYD_ERR_SCALE",
    "N_PARAMS_ARM",
    "arm_jac",
    "arm_rhs",
    "arm_step",
    "arm_step_batch",
]


def arm_rhs(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
            P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched coupled-plant right-hand side: ``x (N, 10)``, ``u (N, 2)``, ``f_tip (N, 2)``, ``P (N, .)``.

    Each row is the first RODAS4 stage of :func:`_arm_one` with ``dt == 0``: the integrator's own
    evaluation and compiled code, called once per row (it also forms the Jacobian, about two
    right-hand sides more). C-contiguous float64 rows reuse the period kernel's compiled signature.
    With effects on, ``x`` is ``(N, 10 + n_extra)`` and so is the result.
    """
    n = _fx.check_state(x, P)
    out = np.empty((x.shape[0], n))
    probe = np.empty(n + n * n)
    one = _one(P)
    for i in range(x.shape[0]):
        one(x[i], u[i], f_tip[i], P[i], 0.0, 1, 1.0, probe)
        out[i] = probe[:n]
    return out


def arm_jac(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
            P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Jacobian ``d(dx/dt)/dx`` of the coupled plant at one state, shape ``(n, n)``, ``n = len(x)``.

    The Jacobian the integrator forms (:func:`_arm_one` with ``dt == 0``): analytic in the rates,
    pressures, spools and effects' states, forward differences in the two joint angles.
    """
    n = _fx.check_state(x, P)
    probe = np.empty(n + n * n)
    _one(P)(x, u, f_tip, P, 0.0, 1, 1.0, probe)
    return probe[n:].reshape((n, n))


def _one(P: NDArray[np.float64]):  # noqa: ANN202 - a compiled kernel
    """The period kernel of the packed plant(s) ``P`` (with effects: compiled at first use)."""
    return arm_fx_kernels._arm_one_fx if _fx.effects_on(P) else _arm_one


def arm_step(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
             P: NDArray[np.float64], dt: float, n_sub: int, tol: float = 0.0) -> NDArray[np.float64]:
    """Advance the coupled plant by one control period ``dt`` [s], inputs held.

    Parameters
    ----------
    x : ndarray, shape (10 + n_extra,)
        State ``[q1, q2, q1', q2', p_a1, p_b1, x_v1, p_a2, p_b2, x_v2]`` (SI), then the effects'
        states (spool velocities [m/s], supply pressure [Pa]) when ``P`` turns them on.
    u : ndarray, shape (2,)
        Valve voltages [V].
    f_tip : ndarray, shape (2,)
        World-frame force on the payload [N].
    P : ndarray, shape (N_PARAMS_ARM,)
        Packed parameters (:func:`~ehagym.physics.coupled.pack_arm`).
    dt, n_sub, tol
        As in :func:`~ehagym.physics.eha_kernels.eha_step` (``tol == 0``: RK4 with ``n_sub``
        sub-steps; ``tol > 0``: error-controlled RODAS4).

    Returns
    -------
    ndarray, shape (10 + n_extra,)
    """
    if not _fx.effects_on(P):
        return _arm_step(x, u, f_tip, P, float(dt), int(n_sub), float(tol))
    return arm_fx_kernels._arm_step_fx(x, u, f_tip, P, float(dt), int(n_sub), float(tol))


def arm_step_batch(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                   P: NDArray[np.float64], dt: float, n_sub: int, tol: float = 0.0,
                   parallel: bool | None = None) -> NDArray[np.float64]:
    """Advance a batch of coupled plants by one control period.

    ``x (N, 10 + n_extra)``, ``u (N, 2)``, ``f_tip (N, 2)``, ``P (N, N_PARAMS_ARM)``
    (C-contiguous float64); ``dt``, ``n_sub``, ``tol`` as in :func:`arm_step`, ``parallel`` as in
    :func:`~ehagym.physics.eha_kernels.eha_step_batch`.
    Returns the new states ``(N, 10 + n_extra)``.
    """
    if parallel is None:
        parallel = x.shape[0] >= PARALLEL_MIN
    kernel = _arm_batch_parallel if parallel else _arm_batch_serial
    if _fx.effects_on(P):
        kernel = arm_fx_kernels.batch_kernel(parallel)
    elif x.shape[-1] != 10:
        raise ValueError(f"state has {x.shape[-1]} entries; the packed plant has 10 (no effects)")
    return kernel(x, u, f_tip, P, float(dt), int(n_sub), float(tol))


