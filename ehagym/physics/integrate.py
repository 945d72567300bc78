"""The integrators: sub-stepping settings and the compiled RODAS4 stages, shared by both plants.

One family, one code path: stepping over one control period ``dt`` with the inputs held
(zero-order hold), ``tol > 0`` gives error-controlled RODAS4 (Hairer & Wanner; linearly implicit,
L-stable, order 4 with an embedded order-3 estimate; analytic Jacobian in every stiff direction)
whose local error stays below ``tol`` times 1 um / 0.1 bar per step, the default of the
environments (``integrator="adaptive"``); ``tol == 0`` gives ``n_sub`` fixed classical RK4
sub-steps (``integrator="rk4"``). :data:`DEFAULT_TOL` = 0.1 is the validated setting: within
0.23 um and 0.011 bar of Radau on the stress steps and the paper's sines of both plants
(``benchmarks/accuracy.py``, ``tests/test_kernels.py``). For RODAS4, ``dt / n_sub`` is the first
trial step of each control period.

At :data:`DEFAULT_SUBSTEP` = 2e-5 s RK4 meets the 1 um / 0.1 bar bound on sine tracking but NOT on
the stress case (223 um, 14 bar in closed loop at ``dp_cr`` = 0.1 bar; it needs about 2.5e-6 s
there): use it only for smooth, unsaturated runs.

The period loops themselves belong to the plants (``_eha_ros`` and ``_eha_hold`` in
:mod:`ehagym.physics.eha_kernels`, ``_arm_one`` in :mod:`ehagym.physics.arm_kernels`): each holds
one call site of its right-hand side and one of its Jacobian, and calls the stage helpers below
(inlined into them, :mod:`ehagym.physics.jit`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ehagym.physics.jit import njit

__all__ = ["BACKENDS", "DEFAULT_SUBSTEP", "DEFAULT_TOL", "INTEGRATORS", "default_n_sub", "n_substeps"]

#: Accepted values of the environments' ``integrator`` argument.
INTEGRATORS = ("adaptive", "rk4")
#: Accepted values of the environments' ``backend`` argument: the compiled kernels (settings that
#: say ``"auto"`` are read as ``"numba"``).
BACKENDS = ("numba",)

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


# ---- linearly implicit stepping: RODAS4 with error control ---------------------------------------
# RODAS4 (Hairer & Wanner, Solving ODEs II, sec. IV.7: order 4, embedded order 3, L-stable, stiffly
# accurate), in the form  G = I / (h gamma) - J;  Y_i = y + sum_j a_ij K_j;
# G K_i = f(Y_i) + sum_j c_ij / h K_j;  y+ = y + sum_j m_j K_j;  local error estimate = K_6.
_R_GAMMA = 0.25
_R_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1.544, 0.0, 0.0, 0.0, 0.0],
    [0.9466785280815826, 0.2557011698983284, 0.0, 0.0, 0.0],
    [3.314825187068521, 2.896124015972201, 0.9986419139977817, 0.0, 0.0],
    [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 0.0],
    [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0],
])
_R_C = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [-5.6688, 0.0, 0.0, 0.0, 0.0],
    [-2.430093356833875, -0.2063599157091915, 0.0, 0.0, 0.0],
    [-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0.0, 0.0],
    [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.7089089320616, 0.0],
    [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054],
])
_R_M = np.array([1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0, 1.0])
_R_STAGES = 6
#: Error-controller limits: step growth/shrink factors and the smallest step as a fraction of dt.
_FAC_MAX, _FAC_MIN, _SAFETY, _H_MIN_FRAC = 5.0, 0.2, 0.9, 1e-7
#: Default tolerance of the error-controlled stepping (local error <= tol * the per-state scales).
DEFAULT_TOL = 0.1


@njit(inline=True)
def _lu(G: NDArray[np.float64], piv: NDArray[np.int64], m: int = -1) -> None:
    """In-place LU factorization with partial pivoting of a small dense matrix.

    ``m >= 0``: of ``G``'s leading ``m x m`` block only (the rest of ``G`` is not read).
    """
    n = G.shape[0] if m < 0 else m
    for k in range(n):
        p = k
        big = abs(G[k, k])
        for i in range(k + 1, n):
            if abs(G[i, k]) > big:
                big = abs(G[i, k])
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                t = G[k, j]
                G[k, j] = G[p, j]
                G[p, j] = t
        inv = 1.0 / G[k, k]
        for i in range(k + 1, n):
            G[i, k] *= inv
            g = G[i, k]
            if g != 0.0:
                for j in range(k + 1, n):
                    G[i, j] -= g * G[k, j]


@njit(inline=True)
def _lu_solve(G: NDArray[np.float64], piv: NDArray[np.int64], B: NDArray[np.float64], s: int) -> None:
    """Solve ``G z = B[s]`` in place (row ``s`` of ``B``) with the factors of :func:`_lu`.

    Indexing the row instead of passing a view of it keeps reference counting out of the stages.
    """
    n = G.shape[0]
    _lu_forward(G, piv, B, s, n)
    for i in range(n - 1, -1, -1):
        acc = B[s, i]
        for j in range(i + 1, n):
            acc -= G[i, j] * B[s, j]
        B[s, i] = acc / G[i, i]


@njit(inline=True)
def _lu_forward(G: NDArray[np.float64], piv: NDArray[np.int64], B: NDArray[np.float64], s: int,
                n: int) -> None:
    """The row swaps and the forward substitution (the unit lower factor) of ``n`` unknowns."""
    for k in range(n):
        p = piv[k]
        if p != k:
            t = B[s, k]
            B[s, k] = B[s, p]
            B[s, p] = t
    for i in range(1, n):
        acc = B[s, i]
        for j in range(i):
            acc -= G[i, j] * B[s, j]
        B[s, i] = acc


@njit(inline=True)
def _u_pattern_size(n: int) -> int:
    """Entries :func:`_u_pattern` writes after ``n`` pivots: a count and ``n`` columns per row."""
    return n + n * n


@njit(inline=True)
def _u_pattern(G: NDArray[np.float64], piv: NDArray[np.int64], n: int) -> None:
    """Where the upper factor of :func:`_lu` (of ``n`` unknowns) is nonzero, for :func:`_lu_solve_u_pattern`.

    Row ``i``'s count of nonzero entries right of the diagonal goes to ``piv[n + i]``, their
    columns (increasing) to ``piv[2 n + i n:]`` (``piv`` holds :func:`_u_pattern_size` entries
    after the pivots).
    """
    for i in range(n):
        c = 0
        row = 2 * n + i * n
        for j in range(i + 1, n):
            if G[i, j] != 0.0:
                piv[row + c] = j
                c += 1
        piv[n + i] = c


@njit(inline=True)
def _lu_solve_u_pattern(G: NDArray[np.float64], piv: NDArray[np.int64], B: NDArray[np.float64], s: int,
                        n: int) -> None:
    """:func:`_lu_solve` of ``n`` unknowns whose back substitution runs over :func:`_u_pattern`'s entries.

    A skipped term is ``0 z_j`` (``+-0``), and subtracting it leaves the sum as it is (unless the
    sum is itself a zero, whose sign it may flip): the numbers of :func:`_lu_solve`. Each row's
    subtractions form a chain that starts with the newest solution entry, so the entries the
    chain no longer waits for are the time saved.
    """
    _lu_forward(G, piv, B, s, n)
    for i in range(n - 1, -1, -1):
        acc = B[s, i]
        row = 2 * n + i * n
        for m in range(piv[n + i]):
            j = piv[row + m]
            acc -= G[i, j] * B[s, j]
        B[s, i] = acc / G[i, i]


@njit(inline=True)
def _ros_form(G: NDArray[np.float64], J: NDArray[np.float64], h: float, piv: NDArray[np.int64]) -> None:
    """``G = I / (h gamma) - J``, factorized in place."""
    n = J.shape[0]
    d = 1.0 / (h * _R_GAMMA)
    for i in range(n):
        for j in range(n):
            G[i, j] = -J[i, j]
        G[i, i] += d
    _lu(G, piv)


@njit(inline=True)
def _ros_coeffs(h: float, ch: NDArray[np.float64]) -> None:
    """``ch[s, j] = c_sj / h`` (as ``c_sj * (1 / h)``) for the stages of step size ``h``."""
    inv_h = 1.0 / h
    for s in range(1, _R_STAGES):
        for j in range(s):
            ch[s, j] = _R_C[s, j] * inv_h


@njit(inline=True)
def _ros_stage_point(y: NDArray[np.float64], K: NDArray[np.float64], s: int,
                     out: NDArray[np.float64]) -> None:
    """Stage point ``Y_s = y + sum_{j<s} a_sj K_j``."""
    for i in range(y.shape[0]):
        acc = y[i]
        for j in range(s):
            acc += _R_A[s, j] * K[j, i]
        out[i] = acc


@njit(inline=True)
def _ros_stage_solve(fs: NDArray[np.float64], K: NDArray[np.float64], s: int, ch: NDArray[np.float64],
                     G: NDArray[np.float64], piv: NDArray[np.int64]) -> None:
    """``K_s = G^-1 (f(Y_s) + sum_{j<s} c_sj / h K_j)`` (``ch`` from :func:`_ros_coeffs`)."""
    _ros_stage_rhs(fs, K, s, ch)
    _lu_solve(G, piv, K, s)


@njit(inline=True)
def _ros_stage_rhs(fs: NDArray[np.float64], K: NDArray[np.float64], s: int, ch: NDArray[np.float64]) -> None:
    """``K_s = f(Y_s) + sum_{j<s} c_sj / h K_j``: the right-hand side of :func:`_ros_stage_solve`."""
    for i in range(fs.shape[0]):
        acc = fs[i]
        for j in range(s):
            acc += ch[s, j] * K[j, i]
        K[s, i] = acc


@njit(inline=True)
def _ros_work(n: int, n_idx: int = 0) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Scratch of one error-controlled period of an ``n``-state plant, in three allocations.

    ``fw (_R_STAGES + 2 n + 6, n)``: rows ``K`` (the stages), ``J``, ``G``, then six vectors
    (``f0``, ``ys``, ``fs`` and three the plant may use); ``ch (_R_STAGES + 1, 2 _R_STAGES)``: row
    ``0 < s < _R_STAGES`` holds the ``c_sj / h`` of :func:`_ros_coeffs`, rows 0 and
    ``_R_STAGES`` are free for the plant;
    ``piv (n + n_idx,)`` int64: the pivots, then ``n_idx`` entries for the plant (the pattern of
    :func:`_u_pattern`).
    """
    return (np.empty((_R_STAGES + 2 * n + 6, n)), np.empty((_R_STAGES + 1, 2 * _R_STAGES)),
            np.empty(n + n_idx, np.int64))


@njit(inline=True)
def _ros_finish(y: NDArray[np.float64], K: NDArray[np.float64], scale: NDArray[np.float64],
                tol: float) -> float:
    """Scaled local error ``max_i |K_6,i| / (tol scale_i)``; NaN counts as a failed step."""
    e = 0.0
    last = _R_STAGES - 1
    for i in range(y.shape[0]):
        r = abs(K[last, i]) / (tol * scale[i])
        if not r <= e:  # also catches NaN
            e = r if r == r else 1e300
    return e


@njit(inline=True)
def _ros_accept(y: NDArray[np.float64], K: NDArray[np.float64], ys: NDArray[np.float64]) -> None:
    """``y += sum_j m_j K_j``, given the last stage point ``ys`` (stiffly accurate method).

    ``m_j = a_6j`` for ``j < 6`` and ``m_6 = 1``, so the sum in order is ``Y_6 + K_6`` exactly.
    """
    for i in range(y.shape[0]):
        y[i] = ys[i] + K[_R_STAGES - 1, i]


@njit(inline=True)
def _ros_start(G: NDArray[np.float64], J: NDArray[np.float64], ch: NDArray[np.float64],
               piv: NDArray[np.int64], fs: NDArray[np.float64], f0: NDArray[np.float64], t: float, h: float,
               dt: float, h_min: float) -> float:
    """Stage 0 of an attempt at ``t`` [s]: the step size (the period's last step ends on ``dt``).

    Forms ``G`` (:func:`_ros_form`) and the ``c_sj / h`` (:func:`_ros_coeffs`) for it and sets
    ``fs = f0``, the first stage's right-hand side; returns the step size [s].
    """
    h = _ros_step_size(t, h, dt, h_min)
    _ros_form(G, J, h, piv)
    _ros_begin(h, ch, fs, f0)
    return h


@njit(inline=True)
def _ros_step_size(t: float, h: float, dt: float, h_min: float) -> float:
    """The step size [s] of an attempt at ``t`` [s]: ``h``, or what is left of ``dt`` near its end."""
    if t + h >= dt - h_min or t + 1.05 * h > dt:
        return dt - t
    return h


@njit(inline=True)
def _ros_begin(h: float, ch: NDArray[np.float64], fs: NDArray[np.float64], f0: NDArray[np.float64]) -> None:
    """The ``c_sj / h`` of step size ``h`` [s] (:func:`_ros_coeffs`) and the first stage's ``fs = f0``."""
    _ros_coeffs(h, ch)
    for i in range(f0.shape[0]):
        fs[i] = f0[i]


@njit(inline=True)
def _ros_control(y: NDArray[np.float64], K: NDArray[np.float64], ys: NDArray[np.float64], e: float,
                 t: float, h: float, h_min: float) -> tuple[float, float, bool]:
    """Accept the attempt (``y`` advanced, :func:`_ros_accept`) or reject it, given its error ``e``.

    Returns the time reached [s], the next step size [s] and whether the step was accepted (the
    next attempt then starts from a fresh right-hand side and Jacobian).
    """
    if e <= 1.0 or h <= h_min:
        _ros_accept(y, K, ys)
        return t + h, h * _ros_factor(e, True), True
    return t, h * _ros_factor(e, False), False


@njit(inline=True)
def _ros_probe_out(f0: NDArray[np.float64], J: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """A period kernel's answer with ``dt == 0``: ``f0`` into ``out[:n]``, then ``J`` row-major."""
    n = f0.shape[0]
    for i in range(n):
        for j in range(n):
            out[n + n * i + j] = J[i, j]
    for i in range(n):
        out[i] = f0[i]


@njit()
def _ros_factor(e: float, accepted: bool) -> float:
    """Step-size factor from the scaled error ``e`` (order-4 controller, limited)."""
    if e <= 0.0:
        return _FAC_MAX
    fac = _SAFETY * e ** -0.25
    if accepted:
        return min(_FAC_MAX, fac)
    return max(_FAC_MIN, min(fac, 0.9))


# ---- stages of a block-triangular plant: pairs of states driven by the inputs alone --------------
# When some states come in pairs whose rates read the pair and the held inputs only (the "driven"
# pairs: a second-order spool's position and velocity) and the others (the "coupled" states) may
# read everything, G is block lower triangular, [[A, 0], [C, D]] with A block diagonal in 2 x 2
# blocks. A stage then solves each pair with its 2 x 2 inverse, moves C k_A to the right-hand side
# and solves D with its LU with partial pivoting: the solution of the whole G in exact arithmetic
# (rounded differently), at the cost of D's size. The plant owes the structure: a rate of a driven
# pair that read another state would be dropped from the solve (``tests/test_effects.py`` checks
# the arm's Jacobians).
@njit(inline=True)
def _ros_start_split(G: NDArray[np.float64], J: NDArray[np.float64], ch: NDArray[np.float64],
                     piv: NDArray[np.int64], fs: NDArray[np.float64], f0: NDArray[np.float64], t: float,
                     h: float, dt: float, h_min: float, drv: NDArray[np.int64],
                     cpl: NDArray[np.int64]) -> float:
    """:func:`_ros_start` of a block-triangular plant: driven pairs ``drv (k, 2)``, coupled ``cpl (m,)``.

    ``G``'s leading ``m x m`` block receives ``D = I / (h gamma) - J[cpl, cpl]``, factorized
    (:func:`_lu`, then :func:`_u_pattern` into ``piv``), and row ``m + b`` the inverse of pair
    ``b``'s block ``I / (h gamma) - J[pair, pair]``, row-major. ``piv`` holds ``m +``
    :func:`_u_pattern_size` ``(m)`` entries.
    """
    h = _ros_step_size(t, h, dt, h_min)
    d = 1.0 / (h * _R_GAMMA)
    m = cpl.shape[0]
    for r in range(m):
        for c in range(m):
            G[r, c] = -J[cpl[r], cpl[c]]
        G[r, r] += d
    _lu(G, piv, m)
    _u_pattern(G, piv, m)
    for b in range(drv.shape[0]):
        i, j = drv[b, 0], drv[b, 1]
        a00 = d - J[i, i]
        a01 = -J[i, j]
        a10 = -J[j, i]
        a11 = d - J[j, j]
        inv = 1.0 / (a00 * a11 - a01 * a10)
        G[m + b, 0] = a11 * inv
        G[m + b, 1] = -a01 * inv
        G[m + b, 2] = -a10 * inv
        G[m + b, 3] = a00 * inv
    _ros_begin(h, ch, fs, f0)
    return h


@njit(inline=True)
def _ros_stage_solve_split(fs: NDArray[np.float64], K: NDArray[np.float64], s: int, ch: NDArray[np.float64],
                           G: NDArray[np.float64], J: NDArray[np.float64], piv: NDArray[np.int64],
                           drv: NDArray[np.int64], cpl: NDArray[np.int64], B: NDArray[np.float64],
                           sb: int) -> None:
    """:func:`_ros_stage_solve` with the factors of :func:`_ros_start_split`; row ``B[sb]`` is scratch.

    The pairs first (their inverses), then the coupled states, ``D k_D = r_D + J[cpl, drv] k_A``
    (:func:`_lu_solve_u_pattern`).
    """
    _ros_stage_rhs(fs, K, s, ch)
    m = cpl.shape[0]
    for b in range(drv.shape[0]):
        i, j = drv[b, 0], drv[b, 1]
        ri = K[s, i]
        rj = K[s, j]
        K[s, i] = G[m + b, 0] * ri + G[m + b, 1] * rj
        K[s, j] = G[m + b, 2] * ri + G[m + b, 3] * rj
    for r in range(m):
        c = cpl[r]
        acc = K[s, c]
        for b in range(drv.shape[0]):
            for e in range(2):
                acc += J[c, drv[b, e]] * K[s, drv[b, e]]
        B[sb, r] = acc
    _lu_solve_u_pattern(G, piv, B, sb, m)
    for r in range(m):
        K[s, cpl[r]] = B[sb, r]
