"""Integrator accuracy against Radau at the 1 um / 0.1 bar bound (prints JSON).

For each plant (single EHA, coupled arm) and case (the stress case: a 20 mm step out and back under
a high-gain P controller, which drives the chambers to within a few hundredths of a bar of p_s and
p_r with the valve saturated; the paper's sines with the 300 + 100 sin(2 pi t) N load on the single
EHA), a Radau closed loop (rtol 1e-10, control at 1 kHz with zero-order hold) gives the reference
states and the held inputs; every scheme then replays those inputs open loop, and the largest
deviation in cylinder position and chamber pressure over the run is reported:

* fixed-step RK4 for a list of sub-steps (the compiled mirror of ``integrate.rk4_hold``);
* error-controlled RODAS4 (``tol > 0`` in ``ehagym.physics.fast``) for a list of tolerances,
  with its average number of attempted steps per control period.

Usage: ``python benchmarks/accuracy.py [--quick] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ehagym.physics import coupled, eha, fast  # noqa: E402
from ehagym.physics.coupled import ArmPlantParams  # noqa: E402
from ehagym.physics.params import EHAParams  # noqa: E402

DT = 1e-3
BOUND_Y = 1e-6  # m
BOUND_P = 0.1e5  # Pa


# ---- plants as (state -> cylinder position, pressures) views and compiled steppers -------------
class EHAPlant:
    name = "EHA"
    n_act = 1

    def __init__(self, p: EHAParams) -> None:
        self.p = p
        self.P = fast.pack(p)
        self.P2 = self.P[None, :]

    def rhs(self, x: np.ndarray, u: np.ndarray, f: np.ndarray) -> np.ndarray:
        return fast.eha_rhs(x[None, :], u[:1], f[:1], self.P2)[0]

    def jac(self, x: np.ndarray, u: np.ndarray, f: np.ndarray) -> np.ndarray:
        return fast.eha_jac(x, float(u[0]), float(f[0]), self.P)

    def step(self, x: np.ndarray, u: np.ndarray, f: np.ndarray, n_sub: int, tol: float) -> np.ndarray:
        return fast.eha_step(x, float(u[0]), float(f[0]), self.P, DT, n_sub, tol)

    def cyl(self, X: np.ndarray) -> np.ndarray:
        return X[:, 0:1]

    def pressures(self, X: np.ndarray) -> np.ndarray:
        return X[:, 2:4]

    def limits(self) -> tuple[float, float]:
        return self.p.p_s, self.p.p_r


class ArmPlant:
    name = "HydraulicArm"
    n_act = 2

    def __init__(self, p: ArmPlantParams) -> None:
        self.p = p
        self.P = fast.pack_arm(p)
        self.P2 = self.P[None, :]

    def rhs(self, x: np.ndarray, u: np.ndarray, f: np.ndarray) -> np.ndarray:
        return fast.arm_rhs(x[None, :], u[None, :], f[None, :], self.P2)[0]

    def jac(self, x: np.ndarray, u: np.ndarray, f: np.ndarray) -> np.ndarray:
        return fast.arm_jac(x, u, f, self.P)

    def step(self, x: np.ndarray, u: np.ndarray, f: np.ndarray, n_sub: int, tol: float) -> np.ndarray:
        return fast.arm_step(x, u, f, self.P, DT, n_sub, tol)

    def cyl(self, X: np.ndarray) -> np.ndarray:
        return coupled.cylinder_kinematics(X, self.p)[0]

    def pressures(self, X: np.ndarray) -> np.ndarray:
        return X[:, [4, 5, 7, 8]]

    def limits(self) -> tuple[float, float]:
        return self.p.upper.p_s, self.p.upper.p_r


def radau_closed_loop(plant, x0, control, load, n_steps: int):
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


def replay(plant, x0, us, fs, n_sub: int, tol: float) -> tuple[np.ndarray, float]:
    x = x0.copy()
    xs = [x]
    t0 = time.perf_counter()
    for u, f in zip(us, fs, strict=True):
        x = plant.step(x, u, f, n_sub, tol)
        xs.append(x)
    return np.array(xs), time.perf_counter() - t0


def errors(plant, X, R) -> tuple[float, float]:
    with np.errstate(invalid="ignore"):
        ey = float(np.nanmax(np.abs(plant.cyl(X) - plant.cyl(R)))) if np.all(np.isfinite(X)) else float("inf")
        ep = float(np.nanmax(np.abs(plant.pressures(X) - plant.pressures(R)))) if np.all(np.isfinite(X)) \
            else float("inf")
    return ey, ep


# ---- cases ----------------------------------------------------------------------------------------
def eha_stress(p: EHAParams, k_p: float = 3000.0, n: int = 500):
    plant = EHAPlant(p)

    def control(k, x, _m):
        return k_p * ((0.02 if k < n // 2 else 0.0) - x[0])
    return plant, radau_closed_loop(plant, eha.equilibrium_state(0.0, 0.0, p), control, lambda k: 0.0, n)


def eha_sine(p: EHAParams, n: int = 5000):
    plant = EHAPlant(p)

    def control(k, x, m):
        e = 0.029 * np.sin(1.4 * np.pi * k * DT) - x[0]
        m["i"] = m.get("i", 0.0) + e * DT
        return 100.0 * e + 15.0 * (m["i"] - e * DT)
    x0 = eha.equilibrium_state(0.0, 300.0, p)
    x0[1] = 0.029 * 1.4 * np.pi
    load = lambda k: 300.0 + 100.0 * np.sin(2 * np.pi * k * DT)  # noqa: E731
    return plant, radau_closed_loop(plant, x0, control, load, n)


def arm_stress(p: ArmPlantParams, k_p: float = 3000.0, n: int = 500):
    plant = ArmPlant(p)

    def control(k, x, _m):
        y = coupled.cylinder_kinematics(x, p)[0]
        target = 0.02 if k < n // 2 else 0.0
        return k_p * (np.array([target, -target]) - y)
    x0 = coupled.equilibrium_state(np.zeros(2), p).reshape(-1)
    return plant, radau_closed_loop(plant, x0, control, lambda k: np.zeros(2), n)


def arm_sine(p: ArmPlantParams, n: int = 5000, k_p: float = 300.0, k_i: float = 300.0):
    plant = ArmPlant(p)
    w = np.array([1.4 * np.pi, 2.0 * np.pi])

    def control(k, x, m):
        y = coupled.cylinder_kinematics(x, p)[0]
        e = 0.029 * np.sin(w * k * DT) - y
        m["i"] = m.get("i", np.zeros(2)) + e * DT
        return k_p * e + k_i * (m["i"] - e * DT)
    x0 = coupled.equilibrium_state(np.zeros(2), p, yd=0.029 * w).reshape(-1)
    return plant, radau_closed_loop(plant, x0, control, lambda k: np.zeros(2), n)


def study(quick: bool = False) -> dict:
    n_sine = 1500 if quick else 5000
    cases = {
        "eha_stress": lambda: eha_stress(EHAParams()),
        "eha_sine": lambda: eha_sine(EHAParams(), n_sine),
        "eha_sine_stiff_corner": lambda: eha_sine(EHAParams().with_theta((3000.0, 3e8, 6e-3, 2e5)), n_sine),
        "arm_stress": lambda: arm_stress(ArmPlantParams()),
        "arm_sine": lambda: arm_sine(ArmPlantParams(), n_sine),
    }
    rk4_subs = [1e-4, 5e-5, 2e-5, 1e-5, 5e-6, 4e-6, 3.33e-6, 2.5e-6]
    tols = [1.0, 0.3, 0.1, 0.03]
    out: dict = {"dt": DT, "bound_m": BOUND_Y, "bound_Pa": BOUND_P, "cases": {}}
    for name, make in cases.items():
        t0 = time.perf_counter()
        plant, (R, U, F) = make()
        t_ref = time.perf_counter() - t0
        p_s, p_r = plant.limits()
        pr = plant.pressures(R)
        res = {"radau_s": t_ref, "n_steps": len(U),
               "closest_to_p_s_bar": float((p_s - pr.max()) / 1e5),
               "closest_to_p_r_bar": float((pr.min() - p_r) / 1e5),
               "cyl_range_mm": [float(plant.cyl(R).min() * 1e3), float(plant.cyl(R).max() * 1e3)],
               "rk4": [], "rodas4": []}
        plant.step(R[0], U[0], F[0], 1, 0.0)  # compile outside the timing
        plant.step(R[0], U[0], F[0], 1, 0.1)
        for h in rk4_subs:
            n_sub = max(1, round(DT / h))
            X, wall = replay(plant, R[0], U, F, n_sub, 0.0)
            ey, ep = errors(plant, X, R)
            res["rk4"].append({"substep_s": DT / n_sub, "err_um": ey * 1e6, "err_bar": ep / 1e5,
                               "ok": bool(ey < BOUND_Y and ep < BOUND_P), "us_per_step": wall / len(U) * 1e6})
        for tol in tols:
            X, wall = replay(plant, R[0], U, F, 1, tol)
            ey, ep = errors(plant, X, R)
            res["rodas4"].append({"tol": tol, "err_um": ey * 1e6, "err_bar": ep / 1e5,
                                  "ok": bool(ey < BOUND_Y and ep < BOUND_P),
                                  "us_per_step": wall / len(U) * 1e6})
        out["cases"][name] = res
        print(f"{name}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    # summary: the largest RK4 sub-step passing every case, and the RODAS4 tolerance used by default
    ok_sub = [r["substep_s"] for r in next(iter(out["cases"].values()))["rk4"]
              if all(any(q["ok"] and q["substep_s"] == r["substep_s"] for q in c["rk4"])
                     for c in out["cases"].values())]
    out["rk4_largest_substep_all_cases_s"] = max(ok_sub) if ok_sub else None
    d = [next(r for r in c["rodas4"] if r["tol"] == fast.DEFAULT_TOL) for c in out["cases"].values()]
    out["rodas4_default_tol"] = fast.DEFAULT_TOL
    out["rodas4_default_worst_err_um"] = max(r["err_um"] for r in d)
    out["rodas4_default_worst_err_bar"] = max(r["err_bar"] for r in d)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1.5 s sines instead of 5 s")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    fast.require()
    res = study(args.quick)
    text = json.dumps(res, indent=1)
    if args.out:
        args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
