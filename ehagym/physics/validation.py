"""Reference cases of the validated stepping: Radau closed loops the integrators are checked against.

Each case runs a closed loop under a tight Radau solution (``scipy.integrate.solve_ivp``, rtol
1e-10, analytic Jacobian; control at 1 kHz, input held over the period) and returns the reference
states with the held inputs and loads; a stepping scheme then replays those inputs open loop
(:func:`replay`) and its largest deviation in cylinder position [m] and chamber pressure [Pa]
(:func:`errors`) is compared with the bound :data:`BOUND_Y` / :data:`BOUND_P` (1 um, 0.1 bar).

Cases: ``*_stress`` (a 20 mm step out and back under a high-gain P controller, which drives the
chambers to within a few hundredths of a bar of ``p_s`` and ``p_r`` with the valve saturated) and
``*_sine`` (the paper's sines; on the single EHA with the 300 + 100 sin(2 pi t) N load), for the
single EHA and the coupled arm. ``tests/test_kernels.py`` asserts the bound on them and
``benchmarks/accuracy.py`` reports the errors of every scheme.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from ehagym.physics import arm_kernels, coupled, eha, eha_kernels
from ehagym.physics.coupled import ArmPlantParams
from ehagym.physics.effects import PlantEffects, extend_state
from ehagym.physics.params import EHAParams, pack

__all__ = [
    "BOUND_P",
    "BOUND_Y",
    "DT",
    "ArmPlant",
    "EHAPlant",
    "arm_sine",
    "arm_stress",
    "eha_sine",
    "eha_stress",
    "errors",
    "radau_closed_loop",
    "replay",
]

Array = NDArray[np.float64]
#: Control period of the cases [s].
DT = 1e-3
#: Accuracy bound in cylinder position [m].
BOUND_Y = 1e-6
#: Accuracy bound in chamber pressure [Pa].
BOUND_P = 0.1e5


# ---- plants as (state -> cylinder position, pressures) views and compiled steppers -------------
class EHAPlant:
    """The single EHA as a case plant: right-hand side, Jacobian, compiled step, outputs."""

    name = "EHA"
    n_act = 1

    def __init__(self, p: EHAParams) -> None:
        self.p = p
        self.P = pack(p)
        self.P2 = self.P[None, :]

    def rhs(self, x: np.ndarray, u: np.ndarray, f: np.ndarray) -> np.ndarray:
        """State derivative at ``x`` with input ``u`` [V] and load ``f`` [N]."""
        return eha_kernels.eha_rhs(x[None, :], u[:1], f[:1], self.P2)[0]

    def jac(self, x: np.ndarray, u: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`rhs` with respect to the state."""
        return eha_kernels.eha_jac(x, float(u[0]), float(f[0]), self.P)

    def step(self, x: np.ndarray, u: np.ndarray, f: np.ndarray, n_sub: int, tol: float) -> np.ndarray:
        """One period ``DT`` of the compiled stepper (``n_sub`` RK4 sub-steps, or RODAS4 at ``tol > 0``)."""
        return eha_kernels.eha_step(x, float(u[0]), float(f[0]), self.P, DT, n_sub, tol)

    def cyl(self, X: np.ndarray) -> np.ndarray:
        """Cylinder positions [m] of the states ``X`` (rows)."""
        return X[:, 0:1]

    def pressures(self, X: np.ndarray) -> np.ndarray:
        """Chamber pressures [Pa] of the states ``X`` (rows)."""
        return X[:, 2:4]

    def limits(self) -> tuple[float, float]:
        """``(p_s, p_r)`` [Pa]."""
        return self.p.p_s, self.p.p_r


class ArmPlant:
    """The coupled arm as a case plant: right-hand side, Jacobian, compiled step, outputs."""

    name = "HydraulicArm"
    n_act = 2

    def __init__(self, p: ArmPlantParams, effects: PlantEffects | None = None) -> None:
        self.p = p
        self.effects = effects
        self.P = coupled.pack_arm(p, effects)
        self.P2 = self.P[None, :]

    def rhs(self, x: np.ndarray, u: np.ndarray, f: np.ndarray) -> np.ndarray:
        """State derivative at ``x`` with input ``u`` [V] and load ``f`` [N]."""
        return arm_kernels.arm_rhs(x[None, :], u[None, :], f[None, :], self.P2)[0]

    def jac(self, x: np.ndarray, u: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`rhs` with respect to the state."""
        return arm_kernels.arm_jac(x, u, f, self.P)

    def step(self, x: np.ndarray, u: np.ndarray, f: np.ndarray, n_sub: int, tol: float) -> np.ndarray:
        """One period ``DT`` of the compiled stepper (``n_sub`` RK4 sub-steps, or RODAS4 at ``tol > 0``)."""
        return arm_kernels.arm_step(x, u, f, self.P, DT, n_sub, tol)

    def cyl(self, X: np.ndarray) -> np.ndarray:
        """Cylinder positions [m] of the states ``X`` (rows)."""
        return coupled.cylinder_kinematics(X, self.p)[0]

    def pressures(self, X: np.ndarray) -> np.ndarray:
        """Chamber pressures [Pa] of the states ``X`` (rows)."""
        return X[:, [4, 5, 7, 8]]

    def limits(self) -> tuple[float, float]:
        """``(p_s, p_r)`` [Pa]."""
        return self.p.upper.p_s, self.p.upper.p_r


def radau_closed_loop(plant: Any, x0: Array, control: Callable[..., Any], load: Callable[[int], Any],
                      n_steps: int) -> tuple[Array, Array, Array]:
    """Radau reference closed loop; returns states (n+1, n_x), inputs (n, n_act), loads (n, n_load)."""
    atol = np.where(np.abs(x0) > 1e3, 1e-3, 1e-12)  # pressures [Pa] vs the rest
    x = x0.copy()
    xs, us, fs = [x], [], []
    mem: dict = {}
    for k in range(n_steps):
        u = np.clip(np.atleast_1d(control(k, x, mem)).astype(float), -10.0, 10.0)
        f = np.atleast_1d(np.asarray(load(k), dtype=float))
        sol = solve_ivp(lambda _t, z, u=u, f=f: plant.rhs(z, u, f), (0.0, DT), x, method="Radau",
                        rtol=1e-10, atol=atol, jac=lambda _t, z, u=u, f=f: plant.jac(z, u, f))
        x = sol.y[:, -1]
        xs.append(x)
        us.append(u)
        fs.append(f)
    return np.array(xs), np.array(us), np.array(fs)


def replay(plant: Any, x0: Array, us: Array, fs: Array, n_sub: int, tol: float) -> tuple[Array, float]:
    """Replay the held inputs ``us`` and loads ``fs`` open loop; ``(states, wall time [s])``."""
    x = x0.copy()
    xs = [x]
    t0 = time.perf_counter()
    for u, f in zip(us, fs, strict=True):
        x = plant.step(x, u, f, n_sub, tol)
        xs.append(x)
    return np.array(xs), time.perf_counter() - t0


def errors(plant: Any, X: Array, R: Array) -> tuple[float, float]:
    """Largest deviation of ``X`` from ``R``: ``(position [m], pressure [Pa])``, inf if not finite."""
    with np.errstate(invalid="ignore"):
        ey = float(np.nanmax(np.abs(plant.cyl(X) - plant.cyl(R)))) if np.all(np.isfinite(X)) else float("inf")
        ep = float(np.nanmax(np.abs(plant.pressures(X) - plant.pressures(R)))) if np.all(np.isfinite(X)) \
            else float("inf")
    return ey, ep


# ---- cases ----------------------------------------------------------------------------------------
Case = tuple[Array, Array, Array]


def eha_stress(p: EHAParams, k_p: float = 3000.0, n: int = 500) -> tuple[EHAPlant, Case]:
    """Single EHA: 20 mm step out and back under ``u = k_p e`` [V/m]; ``(plant, (R, U, F))``."""
    plant = EHAPlant(p)

    def control(k, x, _m):
        return k_p * ((0.02 if k < n // 2 else 0.0) - x[0])
    return plant, radau_closed_loop(plant, eha.equilibrium_state(0.0, 0.0, p), control, lambda k: 0.0, n)


def eha_sine(p: EHAParams, n: int = 5000) -> tuple[EHAPlant, Case]:
    """Single EHA: the paper's sine and load under the paper's PI; ``(plant, (R, U, F))``."""
    plant = EHAPlant(p)

    def control(k, x, m):
        e = 0.029 * np.sin(1.4 * np.pi * k * DT) - x[0]
        m["i"] = m.get("i", 0.0) + e * DT
        return 100.0 * e + 15.0 * (m["i"] - e * DT)
    x0 = eha.equilibrium_state(0.0, 300.0, p)
    x0[1] = 0.029 * 1.4 * np.pi
    load = lambda k: 300.0 + 100.0 * np.sin(2 * np.pi * k * DT)  # noqa: E731
    return plant, radau_closed_loop(plant, x0, control, load, n)


def arm_stress(p: ArmPlantParams, k_p: float = 3000.0, n: int = 500,
               effects: PlantEffects | None = None) -> tuple[ArmPlant, Case]:
    """Arm: +-20 mm steps out and back on both cylinders under ``u = k_p e``; ``(plant, (R, U, F))``.

    ``effects``: the bench effects of :mod:`ehagym.physics.effects` (their states start at rest,
    the supply at ``p_s``).
    """
    plant = ArmPlant(p, effects)

    def control(k, x, _m):
        y = coupled.cylinder_kinematics(x, p)[0]
        target = 0.02 if k < n // 2 else 0.0
        return k_p * (np.array([target, -target]) - y)
    x0 = extend_state(coupled.equilibrium_state(np.zeros(2), p).reshape(-1), effects, p.upper.p_s)
    return plant, radau_closed_loop(plant, x0, control, lambda k: np.zeros(2), n)


def arm_sine(p: ArmPlantParams, n: int = 5000, k_p: float = 300.0, k_i: float = 300.0,
             effects: PlantEffects | None = None) -> tuple[ArmPlant, Case]:
    """Arm: the paper's two sines under a PI per cylinder; ``(plant, (R, U, F))``.

    ``effects`` as in :func:`arm_stress`.
    """
    plant = ArmPlant(p, effects)
    w = np.array([1.4 * np.pi, 2.0 * np.pi])

    def control(k, x, m):
        y = coupled.cylinder_kinematics(x, p)[0]
        e = 0.029 * np.sin(w * k * DT) - y
        m["i"] = m.get("i", np.zeros(2)) + e * DT
        return k_p * e + k_i * (m["i"] - e * DT)
    x0 = extend_state(coupled.equilibrium_state(np.zeros(2), p, yd=0.029 * w).reshape(-1), effects,
                      p.upper.p_s)
    return plant, radau_closed_loop(plant, x0, control, lambda k: np.zeros(2), n)
