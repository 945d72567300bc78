"""How the physics kernels are compiled and run: the numba decorator, inlining, threads.

numba is a core dependency. Every kernel of :mod:`ehagym.physics` is compiled by :func:`njit`
with ``cache=True`` and ``fastmath=False`` (IEEE arithmetic in source order, so results are
reproducible); with ``NUMBA_DISABLE_JIT=1`` the very same functions run as Python and give the
same trajectories (``tests/test_kernels.py`` runs 200 steps both ways). The environments' step
(:mod:`ehagym.envs._kernels`) and the sensor bank (:mod:`ehagym.scenario.sensors`) use the same
decorator, so the compiled step inlines the plant's helpers under one policy.

Batches below :data:`PARALLEL_MIN` envs run on one thread; :func:`set_threads` sets numba's
(process-wide) thread count. Neither changes a result: each env is integrated by one thread.
"""

from __future__ import annotations

import numba as _nb

__all__ = ["PARALLEL_MIN", "get_threads", "njit", "prange", "set_threads"]

#: Batches smaller than this run on one thread: launching a parallel region costs several us (and
#: far more on an oversubscribed machine), more than a few envs' physics.
PARALLEL_MIN = 64

prange = _nb.prange


#: The kernels into which numba inlines their helpers (its IR inliner; see :func:`njit`): the
#: period kernels (RODAS4 of the EHA; RODAS4 and RK4 of the arm, without and with its effects),
#: where a call per right-hand side, Jacobian block, LU and stage that passes arrays costs as much
#: as its arithmetic (an atomic reference count per array), and the elementwise array kernels (one
#: call per element otherwise). Every other caller (the single EHA's RK4 period among them) calls
#: the helpers; helpers of plain numbers (``_valve_s``, ``_rsqrt``, ``_solve2``, ...) are never
#: IR-inlined: LLVM inlines those calls. Each inlined copy is typed, lowered and optimized again,
#: so a period kernel holds one call site of its plant's right-hand side and one of its Jacobian,
#: and the public right-hand side and Jacobian kernels run the period kernel's first stage (``dt ==
#: 0``) instead of a copy of their own.
_INLINE_INTO = frozenset({
    "_eha_ros", "_arm_one", "_arm_one_fx", "v_rsqrt", "v_valve", "v_volumes", "v_beta", "v_stop",
    "v_cyl", "v_spool", "v_pressure_rates", "v_eha_rhs", "v_mount", "v_arm_mass", "v_arm_gravity",
    "v_arm_bias", "v_arm_accel", "v_tip_torque", "v_tip_jac", "v_flow_balance",
    # the environments' step (ehagym.envs._kernels) and the sensor bank's encoder (scenario.sensors)
    "_serial", "_parallel", "plant_outputs", "_positions",
})


def _inline_here(expr: object, caller_ir: object, callee_ir: object) -> bool:
    """Inline a helper into the kernels of :data:`_INLINE_INTO` (numba's inline cost model).

    Calls inside an inlined helper are seen from the same caller, so they are inlined too; every
    other caller keeps the call.
    """
    return caller_ir.func_id.func_name in _INLINE_INTO  # type: ignore[attr-defined]


def njit(parallel: bool = False, inline: bool = False):  # noqa: ANN202 - decorator factory
    """``numba.njit(cache=True, fastmath=False)`` (plain Python under ``NUMBA_DISABLE_JIT=1``).

    ``inline``: a helper of the error-controlled kernels, inlined into them (:func:`_inline_here`).
    Inlining moves no arithmetic: the results are bit for bit those of the calls.
    """
    return _nb.njit(cache=True, fastmath=False, parallel=parallel, error_model="numpy",
                    inline=_inline_here if inline else "never")


def set_threads(n: int | None) -> int:
    """Set numba's thread count for the parallel batch kernels (process-wide); return it.

    ``None`` or ``0`` means every core numba may use (``numba.config.NUMBA_NUM_THREADS``); a
    value above that is capped. Results do not depend on it (each env is integrated by one thread).
    """
    top = int(_nb.config.NUMBA_NUM_THREADS)
    k = top if not n else max(1, min(int(n), top))
    if _nb.config.DISABLE_JIT:
        return k
    _nb.set_num_threads(k)
    return k


def get_threads() -> int:
    """Numba's current thread count (1 under ``NUMBA_DISABLE_JIT=1``)."""
    if _nb.config.DISABLE_JIT:
        return 1
    return int(_nb.get_num_threads())

