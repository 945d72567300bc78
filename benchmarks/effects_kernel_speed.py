"""Speed of the coupled arm kernel with the bench effects on vs off (writes JSON).

A batch of N = 64 arms (``arm_step_batch``, RODAS4 at the default tolerance, dt = 1 ms, one trial
step per period as the envs use) tracks the paper's sines (29 sin(1.4 pi t), 29 sin(2 pi t) mm,
phases spread over the batch) under a PI loop per cylinder, from the reference's state. Each
configuration runs the same loop: no effects, each effect alone, all on (the nominal values of
``ehagym.physics.effects.RANGES``). Reported: env steps per second of CPU (process) time of the
kernel calls alone (the development box is shared; serial dispatch, so one core's time), attempted
RODAS4 steps per period (over the last 20 periods), and each configuration's rate relative to no effects.

Each configuration runs ``--repeats`` times, interleaved with the others; the fastest run is kept.

Usage: ``python benchmarks/effects_kernel_speed.py [--periods 1000] [--repeats 7] [--out PATH]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ehagym.physics import arm_fx_kernels, arm_kernels, coupled, integrate  # noqa: E402
from ehagym.physics.coupled import ArmPlantParams  # noqa: E402
from ehagym.physics.effects import RANGES, PlantEffects, extend_state  # noqa: E402

DT = 1e-3
N = 64
FRICTION = ("coulomb_force", "static_force", "stribeck_velocity")
SPOOL = ("spool_frequency", "spool_damping")
SUPPLY = ("pump_flow", "supply_volume", "relief_gain")


def _effects(fields: tuple[str, ...]) -> PlantEffects | None:
    return PlantEffects(**{k: RANGES[k][0] for k in fields}) if fields else None


def _run(p: ArmPlantParams, effects: PlantEffects | None, periods: int) -> dict[str, float]:
    P = coupled.pack_arm_batch(p, N, effects)
    w = np.array([1.4 * np.pi, 2.0 * np.pi])
    phase = np.linspace(0.0, 2.0 * np.pi, N, endpoint=False)[:, None]
    x0 = coupled.equilibrium_state(0.029 * np.sin(phase) * np.ones(2), p, yd=0.029 * w * np.cos(phase))
    x = np.ascontiguousarray(extend_state(x0, effects, p.upper.p_s))
    integ = np.zeros((N, 2))
    f = np.zeros((N, 2))
    arm_kernels.arm_step_batch(x, f, f, P, DT, 1, integrate.DEFAULT_TOL, parallel=False)  # compile first
    cpu = 0.0
    tries = 0
    one = arm_fx_kernels._arm_one_fx if effects is not None else arm_kernels._arm_one
    for k in range(periods):
        y = coupled.cylinder_kinematics(x[:, :10], p)[0]
        e = 0.029 * np.sin(w * k * DT + phase) - y
        integ += e * DT
        u = np.ascontiguousarray(np.clip(300.0 * e + 300.0 * integ, -10.0, 10.0))
        if k < periods - 20:
            t0 = time.process_time()
            x = arm_kernels.arm_step_batch(x, u, f, P, DT, 1, integrate.DEFAULT_TOL, parallel=False)
            cpu += time.process_time() - t0
            continue
        xn = np.empty_like(x)  # the last 20 periods: one env at a time, counting the steps attempted
        for i in range(N):
            tries += one(x[i], u[i], f[i], P[i], DT, 1, integrate.DEFAULT_TOL, xn[i])
        x = xn
    return {"steps_per_s": N * (periods - 20) / cpu, "cpu_s": cpu, "tries_per_period": tries / (20 * N),
            "max_abs_y_m": float(np.abs(coupled.cylinder_kinematics(x[:, :10], p)[0]).max())}

def main() -> None:
    """Run every configuration and write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "effects_kernel_speed.json"))
    args = ap.parse_args()
    p = ArmPlantParams()
    configs = {"off": (), "friction": FRICTION, "spool": SPOOL, "supply": SUPPLY,
               "all": FRICTION + SPOOL + SUPPLY}
    rows: dict[str, dict[str, float]] = {}
    for _ in range(args.repeats):  # interleaved repeats, the fastest kept (a shared box's noise is one-sided)
        for name, fields in configs.items():
            r = _run(p, _effects(fields), args.periods)
            if name not in rows or r["steps_per_s"] > rows[name]["steps_per_s"]:
                rows[name] = r
    base = rows["off"]["steps_per_s"]
    for r in rows.values():
        r["relative_to_off"] = r["steps_per_s"] / base
    out = {"n_envs": N, "dt": DT, "tol": integrate.DEFAULT_TOL, "periods": args.periods,
           "repeats": args.repeats, "dispatch": "serial",
           "clock": "process CPU time of the arm_step_batch calls",
           "configs": rows}
    text = json.dumps(out, indent=2)
    Path(args.out).write_text(text + "\n", encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
