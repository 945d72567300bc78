"""Randomized plants: every controller on both envs, 5 seeds, 3 s; failures, errors and TV(u).

Usage: ``python benchmarks/randomized_check.py``; writes ``benchmarks/results/study_randomized.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from arm_rollout import rollout  # noqa: E402

NAMES = ["pi", "qlf_dob", "qlf_dob_matched", "blf_dsc"]
ENVS = ["ehagym/EHA-v0", "ehagym/HydraulicArm-v0"]

if __name__ == "__main__":
    res = {}
    print("| env | controller | runs finished | median e_max (mm) | worst e_max (mm) | median sigma_e (mm) "
          "| median TV(u) (V/s) | worst TV(u) (V/s) |")
    print("|---|---|---|---|---|---|---|---|")
    for env_id in ENVS:
        for n in NAMES:
            runs = [rollout(n, None, T=3.0, seed=s, env_id=env_id, randomize=True) for s in range(5)]
            res[f"{env_id}/{n}"] = runs
            ok = [r for r in runs if not r["failed"]]
            em = [max(r["e_max"]) * 1e3 for r in ok]
            sg = [max(r["sigma_e"]) * 1e3 for r in ok]
            tv = [max(r["tv_u"]) for r in ok]
            reasons = [r.get("reason") for r in runs if r["failed"]]
            print(f"| {env_id} | {n} | {len(ok)}/5 {reasons if reasons else ''} | "
                  f"{np.median(em) if em else float('nan'):.3f} | {max(em) if em else float('nan'):.3f} | "
                  f"{np.median(sg) if sg else float('nan'):.3f} | "
                  f"{np.median(tv) if tv else float('nan'):.1f} | {max(tv) if tv else float('nan'):.1f} |")
    (ROOT / "results" / "study_randomized.json").write_text(json.dumps(res, indent=2, default=str))
