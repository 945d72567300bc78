"""Paper scenario on ``ehagym/HydraulicArm-v0`` (nominal, ideal sensors, 3 s, metrics after 0.5 s).

Usage: ``python benchmarks/arm_table.py``; writes ``benchmarks/results/study_arm.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from tune_arm import rollout  # noqa: E402

NAMES = ["pi", "pi_tuned", "qlf_dob", "qlf_dob_matched", "blf_dsc", "blf_dsc_paper", "qlf_dob_paper"]

if __name__ == "__main__":
    res = {}
    print("| controller | arm | e_max (mm) | sigma_e (mm) | mu_e (mm) | x3bar max (bar) | x3bar min (bar) |")
    print("|---|---|---|---|---|---|---|")
    for n in NAMES:
        m = rollout(n, None, T=3.0)
        res[n] = m
        if m["failed"]:
            print(f"| {n} | both | failed ({m.get('reason')}, {m.get('steps')} steps) | | | | |")
            continue
        for i, arm in enumerate(("upper", "fore")):
            print(f"| {n} | {arm} | {m['e_max'][i] * 1e3:.3f} | {m['sigma_e'][i] * 1e3:.3f} | "
                  f"{m['mu_e'][i] * 1e3:+.3f} | {m['x3bar_max'][i] * 1e-5:.2f} | "
                  f"{m['x3bar_min'][i] * 1e-5:.2f} |")
    (ROOT / "results" / "study_arm.json").write_text(json.dumps(res, indent=2))
