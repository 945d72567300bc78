"""The tuning protocol of ``tune_controllers.py`` on ``ehagym/HydraulicArm-v0`` (docs/controllers.md).

Same search boxes, same draws (the first N_RANDOM of seed 0), same local refinement, one budget
for every controller; the scenario is the env's nominal arm with the paper's two sines and its
default load, ideal sensors, 2 s, metrics after 0.5 s; J = max over the two actuators of e_max plus
max of sigma_e; one gain set for both actuators. The budget is smaller than on the single EHA
(the arm env steps at a few ms): N_RANDOM = 30, N_LOCAL = 10 for every controller.

Usage: ``python benchmarks/tune_arm.py [pi|qlf_dob|blf_dsc ...]``; writes
``benchmarks/results/tuning_arm_<name>.json``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from tune_controllers import BOX, PI_BOX, draws, to_config  # noqa: E402

import ehagym  # noqa: E402, F401
from agents.base import make_controller  # noqa: E402

N_RANDOM, N_LOCAL = 30, 10
ENV_ID = "ehagym/HydraulicArm-v0"


def rollout(name: str, config: dict | None, T: float = 2.0, seed: int = 0, env_id: str = ENV_ID,
            **env_kw) -> dict:
    """Run one episode (default: the nominal arm); metrics per actuator (m, Pa)."""
    env = gym.make(env_id, episode_length=T, **env_kw)
    ctrl = make_controller(name, env, config=config, log_signals=False)
    obs, _ = env.reset(seed=seed)
    ctrl.reset()
    e, x3 = [], []
    reason = None
    while True:
        a, _ = ctrl.predict(obs)
        obs, _, term, trunc, info = env.step(a)
        e.append(info["e"])
        x3.append(info["x3bar"])
        if term or trunc:
            reason = info.get("termination_reason") if term else None
            break
    e, x3 = np.array(e), np.array(x3)
    n0 = int(0.5 / env.unwrapped.dt)
    full = len(e) >= int(round(T / env.unwrapped.dt))
    if not full or len(e) <= n0:
        return {"failed": True, "reason": reason, "steps": len(e)}
    sel = e[n0:]
    return {"failed": False, "e_max": np.abs(sel).max(0).tolist(), "sigma_e": sel.std(0, ddof=1).tolist(),
            "mu_e": sel.mean(0).tolist(), "x3bar_max": x3[n0:].max(0).tolist(),
            "x3bar_min": x3[n0:].min(0).tolist(), "e_max_all": np.abs(e).max(0).tolist()}


def cost(name: str, g: dict) -> tuple[float, dict]:
    """J of candidate ``g`` on the nominal arm."""
    try:
        m = rollout(name, to_config(name, g))
    except (FloatingPointError, ValueError):
        return 1e3, {}
    if m["failed"] or not all(math.isfinite(v) for v in m["e_max"]) or max(m["e_max"]) > 0.02:
        return 1e3, m
    return max(m["e_max"]) + max(m["sigma_e"]), m


def tune(name: str) -> dict:
    """Run the protocol for ``name`` on the arm."""
    box = PI_BOX if name == "pi" else BOX
    cands = draws(box, 120, 0)[:N_RANDOM]
    t0 = time.time()
    results = [(*cost(name, g), g) for g in cands]
    best = min(results, key=lambda r: r[0])
    rng = np.random.default_rng(1)
    for _ in range(N_LOCAL):
        g = {k: float(min(max(v * math.exp(0.3 * rng.standard_normal()), box[k][0]), box[k][1]))
             for k, v in best[2].items()}
        j, m = cost(name, g)
        results.append((j, m, g))
        if j < best[0]:
            best = (j, m, g)
    return {"controller": name, "env": ENV_ID, "budget": N_RANDOM + N_LOCAL, "wall_s": time.time() - t0,
            "best_cost": best[0], "best": best[2], "best_config": to_config(name, best[2]),
            "best_metrics": best[1], "n_failed": sum(r[0] >= 1e3 for r in results)}


if __name__ == "__main__":
    out = ROOT / "results"
    out.mkdir(parents=True, exist_ok=True)
    for nm in sys.argv[1:] or ["pi", "qlf_dob", "blf_dsc"]:
        rep = tune(nm)
        (out / f"tuning_arm_{nm}.json").write_text(json.dumps(rep, indent=2))
        print(nm, f"J={rep['best_cost'] * 1e3:.4f} mm", json.dumps(rep["best"]), f"{rep['wall_s']:.0f} s")
