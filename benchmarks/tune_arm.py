"""The arm tuning protocol (docs/controllers.md, "Arm tuning protocol"), frozen before the arm table.

Scenario: ``ehagym/HydraulicArm-v0``, the env's nominal arm with the paper's two sines and its
default load, 2 s, 1 ms control period; one gain set for both actuators. Every controller gets the
same budget: the first ``N_RANDOM`` of the shared draws of ``tune_controllers.py`` (seed 0, each
controller ignoring the dimensions it lacks), then ``N_LOCAL`` log-normal perturbations (sigma 0.3,
seed 1) of the best so far, drawn in rounds of ``N_PROC``. The score is, with ``i`` the actuator::

    J = max_i e_max + max_i sigma_e                       (t >= 0.5 s)  [m]
        + C_TV  * max_i TV_i                              TV = sum |u_k - u_{k-1}| / T   [V/s]
        + C_SAT * max_i (share of steps with |u| >= 0.999 u_max)
        + C_BND * max_i (largest excursion of x3bar past the env's bounds, whole episode)  [bar]

and a run that fails (termination, non-finite, |e| > 20 mm after 0.5 s) costs 1 m. The model-based
controllers use the arm's model mass ``m_model`` (``agents.base.arm_reflected_masses`` of the
nominal arm; ``MODEL`` selects the paper's ``m_1f``/``m_2f`` instead) and adaptation gains
``k_theta`` derived per actuator as on the single EHA, with the ``f22`` regressor rescaled by
``m_1f / m_model`` (``f22 = -x2 / m``).

Usage: ``python benchmarks/tune_arm.py [pi|qlf_dob|blf_dsc|blf_dsc_bench ...]``; writes
``benchmarks/results/tuning_arm_<name>.json``. ``blf_dsc_bench`` is tuned with
``sensors="encoder8bit"`` and the 3 mm barrier of ``blf_dsc_bench.yaml``. Environment variables
for the ablations: ``EHAGYM_ARM_MODEL=paper`` (model mass ``m_1f``/``m_2f``, results
``*_paper_mass.json``), ``EHAGYM_ARM_SCORE=plain`` (J without the chatter, saturation and bound
terms, results ``*_plain_score.json``).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from tune_controllers import BOX, PI_BOX, REGRESSOR_RMS, T_ADAPT, draws  # noqa: E402

import ehagym  # noqa: E402, F401
from agents.base import arm_reflected_masses, make_controller  # noqa: E402
from ehagym.physics.coupled import load_arm_plant_params  # noqa: E402

N_RANDOM, N_LOCAL, N_PROC = 40, 20, 2
#: the env of the protocol; ``EHAGYM_TUNE_ENV=ehagym/EHA-v0`` runs the same J on the single EHA
#: (used for ``blf_dsc_bench``, whose single-EHA gains were picked by hand and chattered)
ENV_ID = os.environ.get("EHAGYM_TUNE_ENV", "ehagym/HydraulicArm-v0")
#: weights of the chatter, saturation and bound terms of J (m per V/s, m per share, m per bar)
C_TV, C_SAT, C_BND = 1e-5, 1e-2, 1e-3
NOMINAL_PLANT = load_arm_plant_params()
#: m_model per actuator: the reflected inertia at mid-stroke of the nominal arm [kg]
M_REFLECTED = arm_reflected_masses(NOMINAL_PLANT)
M_PAPER = (NOMINAL_PLANT.arm.m1, NOMINAL_PLANT.arm.m2)
MODEL = os.environ.get("EHAGYM_ARM_MODEL", "reflected")  # "reflected" or "paper"
#: "full": J as above; "plain": J = e_max + sigma_e only (ablation of the chatter, saturation, bound terms)
SCORE = os.environ.get("EHAGYM_ARM_SCORE", "full")


def rollout(name: str, config: dict | None, T: float = 2.0, seed: int = 0, env_id: str = ENV_ID,
            **env_kw) -> dict:
    """Run one episode (default: the nominal arm); metrics per actuator (m, Pa, V/s)."""
    env = gym.make(env_id, episode_length=T, **env_kw)
    ctrl = make_controller(name, env, config=config, log_signals=False)
    obs, _ = env.reset(seed=seed)
    ctrl.reset()
    e, x3, u = [], [], []
    reason = None
    while True:
        a, _ = ctrl.predict(obs)
        obs, _, term, trunc, info = env.step(a)
        e.append(info["e"])
        x3.append(info["x3bar"])
        u.append(info["u"])
        if term or trunc:
            reason = info.get("termination_reason") if term else None
            break
    e, x3, u = np.array(e), np.array(x3), np.array(u)
    dt = env.unwrapped.dt
    n0 = int(0.5 / dt)
    full = len(e) >= int(round(T / dt))
    if not full or len(e) <= n0:
        return {"failed": True, "reason": reason, "steps": len(e)}
    lo, hi = (np.broadcast_to(np.asarray(b, dtype=float), (e.shape[1],)) for b in env.unwrapped.x3bar_bounds)
    u_max = np.array([p.u_max for p in env.unwrapped.nominal_actuator_params])
    sel = e[n0:]
    over = np.maximum(np.maximum(x3.max(0) - hi, lo - x3.min(0)), 0.0)
    return {"failed": False, "e_max": np.abs(sel).max(0).tolist(), "sigma_e": sel.std(0, ddof=1).tolist(),
            "mu_e": sel.mean(0).tolist(), "x3bar_max": x3.max(0).tolist(), "x3bar_min": x3.min(0).tolist(),
            "x3bar_over_bar": (over * 1e-5).tolist(), "e_max_all": np.abs(e).max(0).tolist(),
            "tv_u": (np.abs(np.diff(u, axis=0)).sum(0) / (len(u) * dt)).tolist(),
            "u_sat": (np.abs(u) >= 0.999 * u_max).mean(0).tolist(),
            "x3bar_bounds": [float(lo[0]), float(hi[0])]}


def arm_k_theta(W3: float, k2: float, k3: float, m_model: float, m_paper: float) -> list[float]:
    """``k_theta`` of ``tune_controllers.adaptation_gains`` with ``f22`` scaled to ``m_model``."""
    r = (REGRESSOR_RMS[0] * m_paper / m_model, *REGRESSOR_RMS[1:])
    return [r[0] ** 2 * T_ADAPT / k2] + [W3 * ri**2 * T_ADAPT / k3 for ri in r[1:]]


def to_config(name: str, g: dict[str, float], model: str = MODEL) -> dict:
    """Arm override for the candidate ``g`` (``per_actuator`` carries ``m_model``, ``k_theta``)."""
    if name.startswith("pi"):
        return {"k_p": g["k_p"], "k_i": g["k_i"]}
    cfg = {k: g[k] for k in ("k1", "k2", "k3", "k4", "W1", "W3", "K_d")}
    cfg["W4"] = g["W3"] / g["c34"]
    cfg.update(tanh_k=1e5, do_init="rest")
    if ENV_ID == "ehagym/EHA-v0":  # one actuator, its own mass: no m_model
        if name.startswith("blf_dsc"):
            cfg["tau"] = [g["tau"]] * 3
            cfg["k_theta"] = arm_k_theta(g["W3"], g["k2"], g["k3"], 1.0, 1.0)
        return cfg
    masses = M_REFLECTED if model == "reflected" else M_PAPER
    per = [{"m_model": m} for m in masses]
    if name.startswith("blf_dsc"):
        cfg["tau"] = [g["tau"]] * 3
        for p, m, mp_ in zip(per, masses, M_PAPER, strict=True):
            p["k_theta"] = arm_k_theta(g["W3"], g["k2"], g["k3"], m, mp_)
    cfg["per_actuator"] = per
    return cfg


def score(m: dict) -> float:
    """J of one rollout's metrics (see the module docstring)."""
    if m["failed"] or not all(math.isfinite(v) for v in m["e_max"]) or max(m["e_max"]) > 0.02:
        return 1e3
    if SCORE == "plain":
        return max(m["e_max"]) + max(m["sigma_e"])
    return (max(m["e_max"]) + max(m["sigma_e"]) + C_TV * max(m["tv_u"]) + C_SAT * max(m["u_sat"])
            + C_BND * max(m["x3bar_over_bar"]))


def env_kw(name: str) -> dict:
    """Env arguments of the tuning scenario of ``name``."""
    return {"sensors": "encoder8bit"} if name == "blf_dsc_bench" else {}


def cost(args: tuple[str, dict]) -> tuple[float, dict]:
    """J of candidate ``g`` on the nominal arm."""
    name, g = args
    try:
        m = rollout(name, to_config(name, g), **env_kw(name))
    except (FloatingPointError, ValueError):
        return 1e3, {}
    return score(m), m


def tune(name: str, pool) -> dict:
    """Run the protocol for ``name`` on the arm."""
    box = PI_BOX if name.startswith("pi") else BOX
    cands = draws(box, 120, 0)[:N_RANDOM]
    t0 = time.time()
    results = [(j, m, g) for (j, m), g in zip(pool.map(cost, [(name, g) for g in cands]), cands, strict=True)]
    best = min(results, key=lambda r: r[0])
    rng = np.random.default_rng(1)
    for _ in range(N_LOCAL // N_PROC):
        gs = [{k: float(min(max(v * math.exp(0.3 * rng.standard_normal()), box[k][0]), box[k][1]))
               for k, v in best[2].items()} for _ in range(N_PROC)]
        for (j, m), g in zip(pool.map(cost, [(name, g) for g in gs]), gs, strict=True):
            results.append((j, m, g))
            if j < best[0]:
                best = (j, m, g)
    return {"controller": name, "env": ENV_ID, "env_kw": env_kw(name), "model": MODEL, "score": SCORE,
            "budget": N_RANDOM + N_LOCAL, "weights": {"C_TV": C_TV, "C_SAT": C_SAT, "C_BND": C_BND},
            "wall_s": time.time() - t0, "best_cost": best[0], "best": best[2],
            "best_config": to_config(name, best[2]), "best_metrics": best[1],
            "n_failed": sum(r[0] >= 1e3 for r in results)}


if __name__ == "__main__":
    out = ROOT / "results"
    out.mkdir(parents=True, exist_ok=True)
    prefix = "tuning_arm_" if ENV_ID == "ehagym/HydraulicArm-v0" else "tuning_eha_"
    suffix = ("" if MODEL == "reflected" else "_paper_mass") + ("" if SCORE == "full" else "_plain_score")
    with mp.get_context("spawn").Pool(N_PROC) as pool:
        for nm in sys.argv[1:] or ["pi", "qlf_dob", "blf_dsc", "blf_dsc_bench"]:
            rep = tune(nm, pool)
            (out / f"{prefix}{nm}{suffix}.json").write_text(json.dumps(rep, indent=2))
            bm = rep["best_metrics"]
            print(nm, f"J={rep['best_cost'] * 1e3:.4f} mm", json.dumps(rep["best"]),
                  "e_max", bm.get("e_max"), "tv", bm.get("tv_u"),
                  "x3", bm.get("x3bar_max"), bm.get("x3bar_min"),
                  f"{rep['wall_s']:.0f} s", flush=True)
