"""The coupled arm's period kernels with the real-bench effects (:mod:`ehagym.physics.effects`).

The period loop of :mod:`ehagym.physics.arm_equations` (``_arm_period``) compiled with the effects
block read: states ``10 + n_extra`` long as the packed flags say (spool velocities, then the
supply pressure). A kernel of its own, compiled the first time a plant with effects is stepped;
the public wrappers of :mod:`ehagym.physics.arm_kernels` (``arm_rhs``, ``arm_jac``, ``arm_step``,
``arm_step_batch``) dispatch here when ``P`` has an effect on. With every effect off it gives the
numbers of ``arm_equations._arm_one`` (the same arithmetic, the state length read from ``P``).

A plant with every state-adding effect on (second-order spools and the finite supply: the bench
presets) runs a copy of the loop compiled for :data:`N_FULL` states, a size the compiler knows,
so it unrolls and schedules the loops over the states, and whose RODAS4 stages solve the block
triangular system they are: a second-order spool's rates read its own position and velocity and
the command only (``effect_kernels.SPOOL_PAIRS``), so each stage solves the two spools' 2 x 2
blocks, then the nine other states with their own LU (``integrate._ros_start_split``; its back
substitution over the nonzero entries of the upper factor, ``integrate._lu_solve_u_pattern``)
instead of one 13 x 13 LU. That is the same solution, rounded differently: its periods agree
with the dense loop's to about 1e-11 relative (``tests/test_effects.py``), in about 15 % less
time. Any other combination runs the copy that reads its size from ``P``, with the dense solves.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ehagym.physics.arm_equations import _arm_period
from ehagym.physics.effect_kernels import batch_out, n_extra_packed
from ehagym.physics.jit import njit, prange

__all__ = ["N_FULL"]

#: States of the arm with the spools second order and the supply finite: 10 + 2 + 1.
N_FULL = 13


@njit()
def _arm_one_fx(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                P: NDArray[np.float64], dt: float, n_sub: int, tol: float, out: NDArray[np.float64]) -> int:
    """``arm_equations._arm_one`` with the effects: ``x``, ``out`` of ``10 + n_extra`` entries.

    With ``dt == 0``, ``out (n + n^2,)`` receives ``f(x)`` and the Jacobian (as ``_arm_one``).
    """
    n = 10 + n_extra_packed(P)
    if n == N_FULL:
        return _arm_period(x, u, f_tip, P, dt, n_sub, tol, out, N_FULL, True, True)
    return _arm_period(x, u, f_tip, P, dt, n_sub, tol, out, n, True, False)


@njit()
def _arm_step_fx(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                 P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    if x.shape[0] != 10 + n_extra_packed(P):
        raise ValueError("the packed plant's effects do not match the state's size (10 + n_extra)")
    out = np.empty(x.shape[0])
    _arm_one_fx(x, u, f_tip, P, dt, n_sub, tol, out)
    return out


@njit()
def _arm_batch_serial_fx(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                         P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = batch_out(x, P)
    for i in range(x.shape[0]):
        _arm_one_fx(x[i], u[i], f_tip[i], P[i], dt, n_sub, tol, out[i])
    return out


@njit(parallel=True)
def _arm_batch_parallel_fx(x: NDArray[np.float64], u: NDArray[np.float64], f_tip: NDArray[np.float64],
                           P: NDArray[np.float64], dt: float, n_sub: int, tol: float) -> NDArray[np.float64]:
    out = batch_out(x, P)
    for i in prange(x.shape[0]):
        _arm_one_fx(x[i], u[i], f_tip[i], P[i], dt, n_sub, tol, out[i])
    return out


def batch_kernel(parallel: bool):  # noqa: ANN201 - a compiled kernel
    """The batch kernel with the effects, threads over the envs or not."""
    return _arm_batch_parallel_fx if parallel else _arm_batch_serial_fx
