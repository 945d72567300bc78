"""Closed-loop helper for the controller tests: single EHA, paper scenario, no env.

``eha.derivative`` (or the numba mirror in :mod:`ehagym.physics.fast` when available) advanced by
RK4 with the input held over each control period; the paper's sine ``y_d = 29 sin(1.4 pi t)`` mm
and load ``F_L = 300 + 100 sin(2 pi t)`` N; ideal sensors; float32 observation as the envs give.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ehagym.envs import layout
from ehagym.physics import eha, fast, integrate
from ehagym.physics.params import EHAParams

AMP, OMEGA = 0.029, 1.4 * math.pi


def paper_reference(t: float, amp: float = AMP, omega: float = OMEGA) -> tuple[float, ...]:
    s, c = math.sin(omega * t), math.cos(omega * t)
    return (amp * s, amp * omega * c, -amp * omega**2 * s, -amp * omega**3 * c, amp * omega**4 * s)


def paper_load(t: float) -> float:
    return 300.0 + 100.0 * math.sin(2.0 * math.pi * t)


def run_eha(
    controller,
    plant: EHAParams | None = None,
    T: float = 2.0,
    dt: float = 1e-3,
    substep: float = 2e-5,
    reference: Callable[[float], tuple[float, ...]] = paper_reference,
    load: Callable[[float], float] = paper_load,
    use_fast: bool = True,
) -> dict[str, np.ndarray]:
    plant = plant or EHAParams()
    n_sub = integrate.n_substeps(dt, substep)
    x = eha.equilibrium_state(reference(0.0)[0], plant.K * reference(0.0)[0] + load(0.0), plant).astype(float)
    fast_ok = use_fast and fast.AVAILABLE
    P = fast.pack(plant) if fast_ok else None
    n = int(round(T / dt))
    out = {k: np.empty(n) for k in ("t", "y", "y_d", "e", "x3bar", "u", "p_a", "p_b", "x_v")}
    u_prev = 0.0
    scale = layout.SCALE
    controller.reset()
    for k in range(n):
        t = k * dt
        r = reference(t)
        vals = np.array([x[0], x[1], x[2], x[3], x[4], r[0], r[1], r[2], r[3], r[4], x[0] - r[0], u_prev])
        obs = (vals / scale).astype(np.float32)
        a, _ = controller.predict(obs)
        u = float(a[0]) * plant.u_max
        fl = load(t)
        for key, val in (("t", t), ("y", x[0]), ("y_d", r[0]), ("e", x[0] - r[0]),
                         ("x3bar", x[2] - plant.v * x[3]), ("u", u), ("p_a", x[2]), ("p_b", x[3]),
                         ("x_v", x[4])):
            out[key][k] = val
        if fast_ok:
            x = fast.eha_step(x, u, fl, P, dt, n_sub)
        else:
            x = integrate.rk4_hold(eha.derivative, x, dt, n_sub, u, fl, plant)
        if not np.all(np.isfinite(x)):
            raise FloatingPointError(f"plant state not finite at t={t:.4f} s: {x}")
        u_prev = float(a[0])
    return out


def metrics(out: dict[str, np.ndarray], t0: float = 0.5) -> dict[str, float]:
    sel = out["t"] >= t0
    e = out["e"][sel]
    return {
        "e_max": float(np.max(np.abs(e))),
        "mu_e": float(np.mean(e)),
        "sigma_e": float(np.std(e, ddof=1)),
        "x3bar_max": float(np.max(out["x3bar"][sel])),
        "x3bar_min": float(np.min(out["x3bar"][sel])),
        "e_max_all": float(np.max(np.abs(out["e"]))),
    }
