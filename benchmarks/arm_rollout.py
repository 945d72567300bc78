"""One nominal or randomized episode of a controller, with the metrics of the arm tables.

Used by ``arm_table.py`` and ``randomized_check.py``: e_max, sigma_e and mu_e on ``t >= 0.5 s``,
``x3bar`` extremes and excursion past the env's bounds, TV(u) ``sum |u_k - u_(k-1)| / T`` [V/s] and
the share of saturated steps, over the whole episode.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import ehagym  # noqa: F401
from agents.base import make_controller


def rollout(name: str, config: dict | None, T: float = 2.0, seed: int = 0,
            env_id: str = "ehagym/HydraulicArm-v0", **env_kw) -> dict:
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


def env_kw(name: str) -> dict:
    """Env arguments of the table row of ``name`` (``blf_dsc_bench`` with the 8-bit encoder)."""
    return {"sensors": "encoder8bit"} if name == "blf_dsc_bench" else {}
