"""Linearization helpers: plant Jacobians, eigenvalues, hydraulic natural frequency and damping.

Users need these to tune controllers (the hydraulic mode sets the usable bandwidth) and to choose
an integrator sub-step (the fastest eigenvalue bounds an explicit method's stable step).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehagym.physics import eha
from ehagym.physics.params import EHAParams

__all__ = ["Linearization", "hydraulic_natural_frequency", "jacobian", "linearize_eha", "modal_summary"]

Array = NDArray[np.float64]

#: Central-difference step per state component of the single EHA, in its units (m, m/s, Pa, Pa, m).
EHA_FD_STEP = np.array([1e-7, 1e-6, 10.0, 10.0, 1e-9])


def jacobian(f: Callable[[Array], Array], x0: ArrayLike, step: ArrayLike) -> Array:
    """Central finite-difference Jacobian ``df/dx`` of ``f`` at ``x0``.

    Parameters
    ----------
    f : callable
        Function of a state vector of shape (n,) returning shape (m,).
    x0 : array_like, shape (n,)
        Operating point.
    step : array_like, shape (n,)
        Perturbation per component, in the component's units.
    """
    x0 = np.asarray(x0, dtype=float)
    step = np.broadcast_to(np.asarray(step, dtype=float), x0.shape)
    cols = []
    for i in range(x0.size):
        e = np.zeros_like(x0)
        e[i] = step[i]
        cols.append((np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2.0 * step[i]))
    return np.stack(cols, axis=-1)


@dataclass(frozen=True)
class Linearization:
    """A linearized plant ``dx' = A dx + B du`` and its modes.

    Attributes
    ----------
    A : ndarray, shape (n, n)
        State Jacobian [1/s in the state's units].
    B : ndarray, shape (n, 1)
        Input Jacobian (per volt).
    eigenvalues : ndarray of complex
        Eigenvalues of ``A`` [1/s], sorted by decreasing magnitude.
    omega_n : float
        Natural frequency of the least-damped oscillatory mode (the hydraulic mode) [rad/s],
        ``nan`` if none.
    zeta : float
        Damping ratio of that mode [-].
    fastest : float
        Largest eigenvalue magnitude [1/s]: an explicit RK4 step is stable below ``2.78 / fastest``.
    """

    A: Array
    B: Array
    eigenvalues: NDArray[np.complex128]
    omega_n: float
    zeta: float
    fastest: float


def modal_summary(A: ArrayLike) -> tuple[NDArray[np.complex128], float, float, float]:
    """Eigenvalues of ``A`` (by decreasing magnitude), ``omega_n`` and ``zeta`` of its hydraulic mode.

    The hydraulic mode is the oscillatory pair (imaginary part > 1e-6 of the magnitude) with the
    smallest damping ratio.
    """
    ev = np.linalg.eigvals(np.asarray(A, dtype=float))
    ev = ev[np.argsort(-np.abs(ev))]
    osc = ev[np.abs(ev.imag) > 1e-6 * np.maximum(np.abs(ev), 1e-30)]
    if osc.size:
        wn = np.abs(osc)
        zt = -osc.real / wn
        i = int(np.argmin(zt))
        omega_n, zeta = float(wn[i]), float(zt[i])
    else:
        omega_n, zeta = math.nan, math.nan
    return ev, omega_n, zeta, float(np.abs(ev).max())


def linearize_eha(x0: ArrayLike, u0: float, f_load: float, params: EHAParams) -> Linearization:
    """Linearize the single EHA, eq. (6), at the operating point ``(x0, u0, f_load)``.

    Parameters
    ----------
    x0 : array_like, shape (5,)
        State ``[y, ydot, p_a, p_b, x_v]`` [m, m/s, Pa, Pa, m]; for a static point use
        :func:`ehagym.physics.eha.equilibrium_state`.
    u0 : float
        Valve voltage [V].
    f_load : float
        External load [N].
    params : EHAParams
        Plant parameters.

    Examples
    --------
    >>> from ehagym.physics import eha
    >>> from ehagym.physics.params import EHAParams
    >>> p = EHAParams()
    >>> x0 = eha.equilibrium_state(0.0, 300.0, p)
    >>> lin = linearize_eha(x0, x0[4] / p.K_sv, 300.0, p)
    >>> round(lin.zeta, 2), round(lin.fastest)  # heavily damped by b = 2200 N s/m; 1/s
    (0.84, 805)
    >>> round(float(hydraulic_natural_frequency(0.0, p)) / (2 * 3.141592653589793))  # Hz, undamped
    71
    """
    x0 = np.asarray(x0, dtype=float)
    A = jacobian(lambda x: eha.derivative(x, u0, f_load, params), x0, EHA_FD_STEP)
    du = 1e-4
    B = ((eha.derivative(x0, u0 + du, f_load, params) - eha.derivative(x0, u0 - du, f_load, params))
         / (2 * du))[:, None]
    ev, wn, zt, fastest = modal_summary(A)
    return Linearization(A=A, B=B, eigenvalues=ev, omega_n=wn, zeta=zt, fastest=fastest)


def hydraulic_natural_frequency(y: ArrayLike, params: EHAParams, mass: float | None = None) -> Array:
    """Undamped hydraulic natural frequency ``sqrt(beta_e/m (A_a^2/V_a + A_b^2/V_b))`` [rad/s].

    Parameters
    ----------
    y : array_like
        Piston position from mid-stroke [m].
    params : EHAParams
        Plant parameters.
    mass : float, optional
        Moving mass [kg] (default ``params.m``); on the arm use the reflected inertia
        ``I / (dL/dq)^2``.
    """
    v_a, v_b = eha.chamber_volumes(y, params)
    m = params.m if mass is None else mass
    return np.sqrt(params.beta_e / m * (params.A_a**2 / v_a + params.A_b**2 / v_b))
