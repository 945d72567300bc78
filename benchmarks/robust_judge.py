"""Judge a controller on fresh randomized arm episodes: failures, RMS error, z1-violation fraction.

Usage: ``python benchmarks/robust_judge.py NAME PRESET FIRST_SEED N [CONFIG_JSON [LABEL]]`` with PRESET
``default`` (``randomize=True``) or ``paper_bounds``; 3 s episodes of ``ehagym/HydraulicArm-v0``,
default termination. Per episode: the feasibility margin (feasible: ``>= 0``), how it ended, and
over ``t >= 0.5 s`` per actuator the RMS error [mm] and the fraction of periods with
``|e| >= k_c1``, over ``0-0.5 s`` the same fraction, and whether ``x3bar`` stayed inside
``x3bar_bounds`` over the first 50 ms. Writes ``benchmarks/results/judge_<NAME>_<PRESET>_<FIRST>.json``
(``judge_<LABEL>_...`` with a label; atomically) and prints a summary.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import ehagym  # noqa: F401
from agents.base import make_controller

OUT = Path(__file__).resolve().parent / "results"
JUDGING = range(5000, 5200)


def run(name: str, preset: str, first: int, n: int, config: dict | None = None) -> dict:
    """Episodes ``first .. first + n - 1``; returns the per-episode records and the summary."""
    rand = True if preset == "default" else preset
    env = gym.make("ehagym/HydraulicArm-v0", randomize=rand, episode_length=3.0)
    ctrl = make_controller(name, env, config=config, log_signals=False)
    kc = env.unwrapped.k_c1
    rows = []
    for seed in range(first, first + n):
        obs, info = env.reset(seed=seed)
        ctrl.reset()
        lo, hi = env.unwrapped.x3bar_bounds
        E, X, end = [], [], None
        while True:
            act, _ = ctrl.predict(obs)
            obs, _, term, trunc, info = env.step(act)
            E.append(info["e"].copy())
            X.append(info["x3bar"].copy())
            if term or trunc:
                end = info.get("termination_reason") if term else None
                break
        E, X = np.array(E), np.array(X)
        w, s = E[500:], E[:500]
        rows.append({
            "seed": seed, "feasibility_margin": float(info["feasibility_margin"]),
            "failed": end is not None, "reason": end, "t_end": float(info["t"]),
            "rms_mm": (np.sqrt((w ** 2).mean(0)) * 1e3).tolist() if len(w) else None,
            "z1_violation": (np.abs(w) >= kc).mean(0).tolist() if len(w) else None,
            "z1_violation_start": (np.abs(s) >= kc).mean(0).tolist(),
            "startup_in_bounds": bool(np.all((X[:50] > lo) & (X[:50] < hi))),
            "x3bar_max_bar": (X.max(0) / 1e5).tolist(),
        })
    return {"controller": name, "preset": preset, "config": config, "episodes": rows,
            "summary": summarize(rows)}


def summarize(rows: list[dict]) -> dict:
    """Counts over feasible episodes; means over the feasible ones that finished."""
    feas = [r for r in rows if r["feasibility_margin"] >= 0.0]
    ok = [r for r in feas if not r["failed"]]
    fin = [r for r in ok if r["rms_mm"] is not None]

    def mean(key):
        return np.array([r[key] for r in fin]).mean(0).tolist() if fin else None

    return {"n": len(rows), "feasible": len(feas), "failed": len(feas) - len(ok),
            "failed_seeds": [(r["seed"], r["reason"], r["t_end"]) for r in feas if r["failed"]],
            "fail_fraction": (len(feas) - len(ok)) / max(len(feas), 1),
            "rms_mm": mean("rms_mm"), "z1_violation": mean("z1_violation"),
            "z1_violation_start": mean("z1_violation_start"),
            "startup_out_of_bounds": sum(not r["startup_in_bounds"] for r in feas)}


def main() -> None:  # noqa: D103
    name, preset, first, n = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    config = json.loads(sys.argv[5]) if len(sys.argv) > 5 else None
    label = sys.argv[6] if len(sys.argv) > 6 else name
    res = run(name, preset, first, n, config)
    res["label"] = label
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"judge_{label}_{preset}_{first}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(res, indent=1))
    os.replace(tmp, path)
    print(json.dumps(res["summary"]))


if __name__ == "__main__":
    main()
