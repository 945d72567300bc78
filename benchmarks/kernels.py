"""Raw throughput and cold-compile time of the compiled plant kernels (prints JSON).

Input sequences per plant (held per 1 ms control period), each replayed from the same start:

* ``tracking``: the paper's sines under a PI loop (EHA: 29 sin(1.4 pi t) mm, load
  300 + 100 sin(2 pi t) N; arm: 29 sin(1.4 pi t) / 29 sin(2 pi t) mm);
* ``stress``: 20 mm step out and back under a P gain of 3000 V/m (valve saturated, chambers within
  a few hundredths of a bar of p_s and p_r);
* ``random``: uniform random voltages in +-10 V every period (RL exploration).

Times are CPU (process) seconds unless named wall: the development box is shared and
oversubscribed, and process time is what a quiet core would take. For each: microseconds per
control period for a single-env call (Python -> numba, one call per
period), fixed-step RK4 at 2e-5 s and at the smallest sub-step in the list, RODAS4 at the default
tolerance, and RODAS4's attempted steps per period; batched env steps/s for N = 1, 16, 256, 1024
(RODAS4, serial and parallel dispatch). Cold compile: a fresh interpreter with an empty
``NUMBA_CACHE_DIR`` compiling every public kernel.

Usage: ``python benchmarks/kernels.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ehagym.physics import arm_kernels, coupled, eha, eha_kernels, integrate  # noqa: E402
from ehagym.physics.coupled import ArmPlantParams, pack_arm  # noqa: E402
from ehagym.physics.params import EHAParams, pack  # noqa: E402

DT = 1e-3
TOL = integrate.DEFAULT_TOL


def _eha_sequences(n: int, seed: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    p = EHAParams()
    P = pack(p)
    out = {}
    # tracking (PI on the paper's sine)
    x = eha.equilibrium_state(0.0, 300.0, p)
    x[1] = 0.029 * 1.4 * np.pi
    x0 = x.copy()
    us, fs, integ = [], [], 0.0
    for k in range(n):
        e = 0.029 * np.sin(1.4 * np.pi * k * DT) - x[0]
        u = float(np.clip(100.0 * e + 15.0 * integ, -10, 10))
        integ += e * DT
        f = 300.0 + 100.0 * np.sin(2 * np.pi * k * DT)
        us.append(u)
        fs.append(f)
        x = eha_kernels.eha_step(x, u, f, P, DT, 1, TOL)
    out["tracking"] = (x0, np.array(us), np.array(fs))
    x = eha.equilibrium_state(0.0, 0.0, p)
    x0 = x.copy()
    us = []
    for k in range(n):
        u = float(np.clip(3000.0 * ((0.02 if (k // 250) % 2 == 0 else 0.0) - x[0]), -10, 10))
        us.append(u)
        x = eha_kernels.eha_step(x, u, 0.0, P, DT, 1, TOL)
    out["stress"] = (x0, np.array(us), np.zeros(n))
    out["random"] = (x0, np.random.default_rng(seed).uniform(-10, 10, n), np.zeros(n))
    return out


def _arm_sequences(n: int, seed: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    p = ArmPlantParams()
    P = pack_arm(p)
    w = np.array([1.4 * np.pi, 2.0 * np.pi])
    zero = np.zeros(2)
    out = {}
    x = coupled.equilibrium_state(np.zeros(2), p, yd=0.029 * w).reshape(-1)
    x0 = x.copy()
    us, integ = [], np.zeros(2)
    for k in range(n):
        e = 0.029 * np.sin(w * k * DT) - coupled.cylinder_kinematics(x, p)[0]
        u = np.clip(300.0 * e + 300.0 * integ, -10, 10)
        integ += e * DT
        us.append(u)
        x = arm_kernels.arm_step(x, u, zero, P, DT, 1, TOL)
    out["tracking"] = (x0, np.array(us), np.zeros((n, 2)))
    x = coupled.equilibrium_state(np.zeros(2), p).reshape(-1)
    x0 = x.copy()
    us = []
    for k in range(n):
        tgt = 0.02 if (k // 250) % 2 == 0 else 0.0
        u = np.clip(3000.0 * (np.array([tgt, -tgt]) - coupled.cylinder_kinematics(x, p)[0]), -10, 10)
        us.append(u)
        x = arm_kernels.arm_step(x, u, zero, P, DT, 1, TOL)
    out["stress"] = (x0, np.array(us), np.zeros((n, 2)))
    out["random"] = (x0, np.random.default_rng(seed).uniform(-10, 10, (n, 2)), np.zeros((n, 2)))
    return out


def _time_single(step, x0, us, fs, repeats: int = 3) -> float:
    """Microseconds of CPU time per period (process time: robust on a shared, oversubscribed box)."""
    best = float("inf")
    for _ in range(repeats):
        x = x0.copy()
        t0 = time.process_time()
        for u, f in zip(us, fs, strict=True):
            x = step(x, u, f)
        best = min(best, time.process_time() - t0)
    return best / len(us) * 1e6


def _tries(ros, x0, us, fs, P, scalar: bool) -> float:
    out = np.empty(x0.shape[0])
    x = x0.copy()
    total = 0
    for u, f in zip(us, fs, strict=True):
        total += ros(x, float(u) if scalar else u, float(f) if scalar else f, P, DT, 1, TOL, out)
        x = out.copy()
    return total / len(us)


def plant_bench(plant: str, n: int, env_steps: int) -> dict:
    if plant == "eha":
        seqs = _eha_sequences(n)
        P = pack(EHAParams())

        def step_fn(n_sub, tol):
            return lambda x, u, f: eha_kernels.eha_step(x, u, f, P, DT, n_sub, tol)
        batch, ros, scalar = eha_kernels.eha_step_batch, eha_kernels._eha_ros, True
    else:
        seqs = _arm_sequences(n)
        P = pack_arm(ArmPlantParams())

        def step_fn(n_sub, tol):
            return lambda x, u, f: arm_kernels.arm_step(x, u, f, P, DT, n_sub, tol)
        batch, ros, scalar = arm_kernels.arm_step_batch, arm_kernels._arm_one, False
    res: dict = {}
    for regime, (x0, us, fs) in seqs.items():
        r = {"rk4_2e-5_us": _time_single(step_fn(50, 0.0), x0, us, fs),
             "rk4_2.5e-6_us": _time_single(step_fn(400, 0.0), x0, us[: n // 4], fs[: n // 4], 1),
             "rodas4_us": _time_single(step_fn(1, TOL), x0, us, fs),
             "rodas4_steps_per_period": _tries(ros, x0, us, fs, P, scalar), "batch": []}
        for nb in (1, 16, 256, 1024):
            m = max(10, min(len(us), env_steps // nb))
            X = np.ascontiguousarray(np.tile(x0, (nb, 1)))
            PP = np.ascontiguousarray(np.tile(P, (nb, 1)))
            row = {"num_envs": nb, "n_steps": m}
            for par in ((False, True) if nb > 1 else (False,)):
                Xi = X.copy()
                UU = [np.ascontiguousarray(np.broadcast_to(us[k], (nb,) + np.shape(us[k]))) for k in range(m)]
                FF = [np.ascontiguousarray(np.broadcast_to(fs[k], (nb,) + np.shape(fs[k]))) for k in range(m)]
                batch(Xi, UU[0], FF[0], PP, DT, 1, TOL, parallel=par)
                t0, c0 = time.perf_counter(), time.process_time()
                for k in range(m):
                    Xi = batch(Xi, UU[k], FF[k], PP, DT, 1, TOL, parallel=par)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                key = "parallel" if par else "serial"
                row[key] = nb * m / wall  # env steps per wall second
                row[key + "_per_cpu_s"] = nb * m / cpu  # env steps per CPU second (all threads)
            r["batch"].append(row)
        res[regime] = r
        print(f"kernels {plant} {regime}: rodas4 {r['rodas4_us']:.1f} us/step", file=sys.stderr, flush=True)
    return res


_COMPILE_SNIPPET = r"""
import time, json
t0 = time.perf_counter(); c0 = time.process_time()
import numpy as np
from ehagym.physics import arm_kernels, eha_kernels
from ehagym.physics.coupled import ArmPlantParams, pack_arm
from ehagym.physics.params import EHAParams, pack
P = pack(EHAParams()); PA = pack_arm(ArmPlantParams())
t_imp = time.perf_counter() - t0
x = np.zeros(5); X = np.zeros((2, 5)); U = np.zeros(2)
xa = np.zeros(10); XA = np.zeros((2, 10)); UA = np.zeros((2, 2))
for tol in (0.0, 0.1):
    eha_kernels.eha_step(x, 0.0, 0.0, P, 1e-3, 1, tol)
    eha_kernels.eha_step_batch(X, U, U, np.tile(P, (2, 1)), 1e-3, 1, tol, parallel=False)
    eha_kernels.eha_step_batch(X, U, U, np.tile(P, (2, 1)), 1e-3, 1, tol, parallel=True)
t_eha = time.perf_counter() - t0
for tol in (0.0, 0.1):
    arm_kernels.arm_step(xa, UA[0], UA[0], PA, 1e-3, 1, tol)
    arm_kernels.arm_step_batch(XA, UA, UA, np.tile(PA, (2, 1)), 1e-3, 1, tol, parallel=False)
    arm_kernels.arm_step_batch(XA, UA, UA, np.tile(PA, (2, 1)), 1e-3, 1, tol, parallel=True)
eha_kernels.eha_rhs(X, U, U, np.tile(P, (2, 1))); eha_kernels.eha_jac(x, 0.0, 0.0, P)
arm_kernels.arm_rhs(XA, UA, UA, np.tile(PA, (2, 1))); arm_kernels.arm_jac(xa, UA[0], UA[0], PA)
print(json.dumps({"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                  "import_wall_s": t_imp, "eha_kernels_wall_s": t_eha}))
"""


def compile_time() -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)
        for label in ("cold", "warm_from_cache"):
            res = subprocess.run([sys.executable, "-c", _COMPILE_SNIPPET], env=env, cwd=ROOT,
                                 capture_output=True, text=True, timeout=900)
            out[label] = json.loads(res.stdout.strip().splitlines()[-1]) if res.returncode == 0 else \
                {"error": res.stderr[-2000:]}
    return out


def main(quick: bool = False) -> dict:
    import numba

    n = 1000 if quick else 2000
    env_steps = 100_000 if quick else 400_000
    out = {"cpu_count": os.cpu_count(), "numba_threads": numba.get_num_threads(),
           "threading_layer": None, "loadavg_start": os.getloadavg(), "tol": TOL}
    out["eha"] = plant_bench("eha", n, env_steps)
    out["arm"] = plant_bench("arm", n, env_steps)
    try:
        out["threading_layer"] = numba.threading_layer()
    except ValueError:
        pass
    out["compile"] = compile_time()
    out["loadavg_end"] = os.getloadavg()
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    print(json.dumps(main(ap.parse_args().quick), indent=1))
