"""Tuning protocol of the analytic controllers (docs/controllers.md, "Tuning protocol").

One protocol and one budget for every controller, run once and frozen before any benchmark:

* scenario: single EHA, paper sine y_d = 29 sin(1.4 pi t) mm, load F_L = 300 + 100 sin(2 pi t) N,
  1 ms control period, RK4 sub-step 2e-5 s, ideal sensors, 2 s, metrics on t >= 0.5 s;
* plants: nominal, and the theta corners all-min and all-max of the paper's bounds;
* cost J = max over plants of e_max + max over plants of sigma_e (a run that leaves +-10 mm or
  goes non-finite costs 1e3 m);
* budget: N_RANDOM = 120 log-uniform draws from the shared search box (seed 0; the same draws for
  every model-based controller, each ignoring the dimensions it does not have), then N_LOCAL = 40
  log-normal perturbations (sigma 0.3, seed 1) around the best; the best of the 160 is kept.

Usage: ``python benchmarks/tune_controllers.py [pi|qlf_dob|blf_dsc ...]``; writes
``benchmarks/results/tuning_<name>.json``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from eha_loop import metrics, run_eha  # noqa: E402

from agents.base import build_controller  # noqa: E402
from ehagym.physics.params import EHAParams  # noqa: E402

N_RANDOM, N_LOCAL = 120, 40
T_EPISODE = 2.0
NOMINAL = EHAParams()
THETA_MIN = (1500.0, 2e8, 5e-3, 1e5)
THETA_MAX = (3000.0, 3e8, 6e-3, 2e5)
PLANTS = {"nominal": NOMINAL, "theta_min": NOMINAL.with_theta(THETA_MIN),
          "theta_max": NOMINAL.with_theta(THETA_MAX)}

#: shared search box (log-uniform); name: (lo, hi). Rates are kept at k dt <= 2 at dt = 1 ms. (A wider
#: box, k1 <= 1000, k2..k4 <= 3000, tau >= 0.2 ms, tried once with the same budget before freezing,
#: gave a worse best cost for both BLF-DSC and QLF-DOB: 0.0124 and 0.135 mm against 0.0096 and 0.107.)
BOX = {
    "k1": (10.0, 300.0), "k2": (50.0, 2000.0), "k3": (50.0, 2000.0), "k4": (50.0, 1000.0),
    "W1": (10.0, 1e5), "W3": (1e2, 1e8), "c34": (1e-7, 1e-2), "K_d": (50.0, 1000.0),
    "tau": (5e-4, 4e-3),  # BLF-DSC only
}
PI_BOX = {"k_p": (20.0, 400.0), "k_i": (1.0, 3000.0)}

#: RMS of the adaptation regressors z2-free parts on the nominal paper run (controller units mm, MPa):
#: f22, f31, f32, g3 x4bar; the adaptation gains follow k_theta_i = W_i E[r_i^2] T_a / k_i.
REGRESSOR_RMS = (26.1, 1.48e-6, 1.65e5, 7.39e-3)
T_ADAPT = 0.1


def adaptation_gains(W3: float, k2: float, k3: float, T_a: float = T_ADAPT) -> list[float]:
    """``k_theta`` giving each estimate a time constant ~T_a [s] (docs/controllers.md)."""
    r = REGRESSOR_RMS
    return [r[0] ** 2 * T_a / k2] + [W3 * ri**2 * T_a / k3 for ri in r[1:]]


def to_config(name: str, g: dict[str, float]) -> dict:
    """Controller config for the candidate ``g``."""
    if name == "pi":
        return {"k_p": g["k_p"], "k_i": g["k_i"]}
    cfg = {k: g[k] for k in ("k1", "k2", "k3", "k4", "W1", "W3", "K_d")}
    cfg["W4"] = g["W3"] / g["c34"]
    cfg.update(tanh_k=1e5, do_init="rest")
    if name == "blf_dsc":
        cfg.update(tau=[g["tau"]] * 3, k_theta=adaptation_gains(g["W3"], g["k2"], g["k3"]))
    return cfg


def cost(name: str, g: dict[str, float]) -> tuple[float, dict]:
    """Cost J of candidate ``g`` and the per-plant metrics."""
    cfg = to_config(name, g)
    per = {}
    for pname, plant in PLANTS.items():
        ctrl = build_controller(name, [NOMINAL], 1e-3, config=cfg, log_signals=False)
        try:
            out = run_eha(ctrl, plant=plant, T=T_EPISODE)
        except FloatingPointError:
            return 1e3, {}
        m = metrics(out)
        if not math.isfinite(m["e_max"]) or np.max(np.abs(out["e"][200:])) > 0.01:
            return 1e3, {}
        per[pname] = m
    j = max(m["e_max"] for m in per.values()) + max(m["sigma_e"] for m in per.values())
    return j, per


def draws(box: dict, n: int, seed: int) -> list[dict[str, float]]:
    """Log-uniform draws from ``box``."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append({k: float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
                    for k, (lo, hi) in box.items()})
    return out


def tune(name: str) -> dict:
    """Run the protocol for ``name``."""
    box = PI_BOX if name == "pi" else BOX
    cands = draws(box, N_RANDOM, 0)
    results = []
    t0 = time.time()
    for g in cands:
        j, per = cost(name, g)
        results.append((j, g, per))
    best = min(results, key=lambda r: r[0])
    rng = np.random.default_rng(1)
    for _ in range(N_LOCAL):
        g = {k: float(min(max(v * math.exp(0.3 * rng.standard_normal()), box[k][0]), box[k][1]))
             for k, v in best[1].items()}
        j, per = cost(name, g)
        results.append((j, g, per))
        if j < best[0]:
            best = (j, g, per)
    rep = {"controller": name, "budget": N_RANDOM + N_LOCAL, "wall_s": time.time() - t0,
           "best_cost": best[0], "best": best[1], "best_config": to_config(name, best[1]),
           "best_metrics": best[2], "n_failed": sum(r[0] >= 1e3 for r in results)}
    return rep


if __name__ == "__main__":
    names = sys.argv[1:] or ["pi", "qlf_dob", "blf_dsc"]
    outdir = ROOT / "benchmarks" / "results"
    outdir.mkdir(parents=True, exist_ok=True)
    for nm in names:
        rep = tune(nm)
        (outdir / f"tuning_{nm}.json").write_text(json.dumps(rep, indent=2))
        print(nm, f"J={rep['best_cost'] * 1e3:.4f} mm", json.dumps(rep["best"]), f"{rep['wall_s']:.0f} s")
