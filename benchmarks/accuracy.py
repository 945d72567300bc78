"""Integrator accuracy against Radau at the 1 um / 0.1 bar bound (prints JSON).

For each plant (single EHA, coupled arm) and case (the stress case: a 20 mm step out and back under
a high-gain P controller, which drives the chambers to within a few hundredths of a bar of p_s and
p_r with the valve saturated; the paper's sines with the 300 + 100 sin(2 pi t) N load on the single
EHA), a Radau closed loop (rtol 1e-10, control at 1 kHz with zero-order hold) gives the reference
states and the held inputs (the cases of :mod:`ehagym.physics.validation`); every scheme then
replays those inputs open loop, and the largest deviation in cylinder position and chamber pressure
over the run is reported:

* fixed-step RK4 for a list of sub-steps (the compiled kernels, ``tol = 0``);
* error-controlled RODAS4 (``tol > 0`` in ``ehagym.physics.integrate``) for a list of tolerances,
  with its average number of attempted steps per control period.

Usage: ``python benchmarks/accuracy.py [--quick] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ehagym.physics import integrate  # noqa: E402
from ehagym.physics.coupled import ArmPlantParams  # noqa: E402
from ehagym.physics.params import EHAParams  # noqa: E402
from ehagym.physics.validation import (  # noqa: E402
    BOUND_P,
    BOUND_Y,
    DT,
    arm_sine,
    arm_stress,
    eha_sine,
    eha_stress,
    errors,
    replay,
)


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
    d = [next(r for r in c["rodas4"] if r["tol"] == integrate.DEFAULT_TOL) for c in out["cases"].values()]
    out["rodas4_default_tol"] = integrate.DEFAULT_TOL
    out["rodas4_default_worst_err_um"] = max(r["err_um"] for r in d)
    out["rodas4_default_worst_err_bar"] = max(r["err_bar"] for r in d)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1.5 s sines instead of 5 s")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    res = study(args.quick)
    text = json.dumps(res, indent=1)
    if args.out:
        args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
