"""Judge a controller on fresh randomized arm episodes: failures, RMS error, z1-violation fraction.

Usage: ``python benchmarks/robust_judge.py NAME PRESET FIRST_SEED N [CONFIG_JSON [LABEL]]`` with PRESET
``default`` (``randomize=True``) or ``paper_bounds``; 3 s episodes of ``ehagym/HydraulicArm-v0``,
default termination, through the one episode loop (:func:`ehagym.evaluation.episode.run_controller`).
Per episode: the feasibility margin (feasible: ``>= 0``), how it ended, and per actuator the
metrics of :mod:`ehagym.evaluation.metrics`: the RMS error [mm] and the share of periods with
``|e| >= k_c1`` over the window ``t >= 0.5 s``, the same share over the start ``t < 0.5 s``, and
whether ``x3bar`` stayed inside ``x3bar_bounds`` over the first 50 ms. Writes
``benchmarks/results/judge_<NAME>_<PRESET>_<FIRST>.json`` (``judge_<LABEL>_...`` with a label;
atomically) and prints a summary.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ehagym.evaluation.cases import ARM_ENV_ID  # noqa: E402
from ehagym.evaluation.episode import run_controller  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
JUDGING = range(5000, 5200)


def _record(seed: int, out) -> dict:
    """The judge's row of one episode."""
    r, tr, acts = out.result, out.trace, out.result.actuators
    reason = r.termination_reason if r.terminated else (r.reason if r.status != "ok" else None)
    start_ok = tr is not None and bool(np.all(tr.x3bar_upper[:50] < 0) and np.all(tr.x3bar_lower[:50] < 0))
    return {
        "seed": seed, "feasibility_margin": r.feasibility_margin,
        "failed": r.status != "ok", "reason": reason, "t_end": r.n_steps * 1e-3,
        "rms_mm": [a.rmse * 1e3 for a in acts] if acts else None,
        "z1_violation": [a.z1_violation_fraction for a in acts] if acts else None,
        "z1_violation_start": [a.z1_violation_fraction_start for a in acts] if acts else None,
        "startup_in_bounds": start_ok,
        "x3bar_max_bar": None if tr is None else (tr.x3bar.max(axis=0) / 1e5).tolist(),
    }


def run(name: str, preset: str, first: int, n: int, config: dict | None = None) -> dict:
    """Episodes ``first .. first + n - 1``; returns the per-episode records and the summary."""
    rand = True if preset == "default" else preset
    kw = {"randomize": rand, "episode_length": 3.0}
    rows = [_record(seed, run_controller(ARM_ENV_ID, name, seed=seed, config=config, env_kwargs=kw))
            for seed in range(first, first + n)]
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
