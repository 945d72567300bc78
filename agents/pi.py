"""PI baseline of section IV: ``u = k_p (y_d - x_1) + k_i * integral (y_d - x_1) dt`` (SI, V/m).

The integral is advanced by forward Euler at the control period. Anti-windup is conditional
integration: while the unsaturated command is beyond ``+-u_max`` and the error would drive it
further out, the integrator is frozen (the paper does not say how its PI handles saturation).
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from numpy.typing import NDArray
from pydantic import Field
from pydantic.dataclasses import dataclass

from agents.base import Reproduction, declare
from agents.kernels import NF, begin_row, measurements, njit, normalized, pmax, pmin
from agents.law import CONFIG_CFG, Y_D, ActuatorController, Y

__all__ = ["PIConfig", "PIController", "pi", "pi_kernel", "pi_tuned"]


@dataclass(config=CONFIG_CFG)
class PIConfig:
    """PI gains (SI).

    Attributes
    ----------
    k_p : float
        Proportional gain [V/m] (paper: 100).
    k_i : float
        Integral gain [V/(m s)] (paper: 15).
    anti_windup : bool
        Freeze the integrator while saturated in the error's direction.
    """

    k_p: Annotated[float, Field(ge=0.0, le=1e6)] = 100.0
    k_i: Annotated[float, Field(ge=0.0, le=1e8)] = 15.0
    anti_windup: bool = True


# constants P: k_p, k_i, anti_windup (0/1), dt, u_max; state S: integral [m s]
_KP, _KI, _AW, _DT, _UMAX = range(5)


@njit
def _pi_law(m: NDArray, p: NDArray, s: NDArray, sg: NDArray) -> float:
    """One step of one actuator: measurements ``m`` (SI), constants ``p``, state ``s`` (in place)."""
    e = m[Y_D] - m[Y]  # tracking error y_d - y [m]
    u_max = p[_UMAX]
    dt = p[_DT]
    u = p[_KP] * e + p[_KI] * (s[0] + e * dt)
    saturated = (u > u_max and e > 0.0) or (u < -u_max and e < 0.0)
    if not (p[_AW] != 0.0 and saturated):
        s[0] += e * dt
    u = p[_KP] * e + p[_KI] * s[0]
    u = pmin(pmax(u, -u_max), u_max)
    sg[0] = -e
    sg[1] = s[0]
    sg[2] = u
    return u


@njit
def pi_kernel(obs, envs, starts, P, S, S0, out, sig):  # noqa: ANN001, ANN201 - kernel signature
    """The PI law over a batch (signature in :mod:`agents.kernels`)."""
    m = np.empty(NF)
    for r in range(envs.shape[0]):
        i = begin_row(envs, starts, S, S0, r)
        for j in range(P.shape[1]):
            u = _pi_law(measurements(obs, r, j, m), P[i, j], S[i, j], sig[r, j])
            out[r, j] = normalized(u, P[i, j, _UMAX])


class PIController(ActuatorController):
    """PI position controller of one actuator (see the module docstring)."""

    signals = ("z1", "integral", "u")
    kernel = pi_kernel

    def constants(self) -> NDArray[np.float64]:
        """``(k_p, k_i, anti_windup, dt, u_max)``."""
        c = self.config
        return np.array([c.k_p, c.k_i, 1.0 if c.anti_windup else 0.0, self.dt, self.params.u_max])

    def initial_state(self) -> NDArray[np.float64]:
        """The integral, zero."""
        return np.zeros(1)


# the named controllers of this law (entry points of ``ehagym.controllers`` in pyproject.toml)
pi = declare("pi", PIController, PIConfig, "pi.yaml", "the paper's PI, k_p = 100, k_i = 15 (SI)",
             box="pi.yaml", reproduce=Reproduction("PI"))
pi_tuned = declare("pi_tuned", PIController, PIConfig, "pi_tuned.yaml",
                   "PI with faster gains than the paper's", reproduce=Reproduction("PI", study="pi"))
