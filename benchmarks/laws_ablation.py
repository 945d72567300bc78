"""Each start-up / saturation fix of the default laws undone alone, through the harness.

Usage: ``python benchmarks/laws_ablation.py PRESET [FIRST N]`` with PRESET ``true`` or
``paper_bounds`` (default seeds 1000-1099, the committed 100-episode randomized benchmark).
Every row is one ``ehagym evaluate`` run (``ehagym/HydraulicArm-v0``, 3 s, default termination and
feasibility rule, ``--workers 2``) of one controller with the overrides of the row; the headline of
its ``summary.json`` (failures among the feasible episodes, z1-violation fractions, RMS error, both
pooled over the actuators as the harness reports them) goes to
``benchmarks/results/laws_ablation_<PRESET>_<FIRST>.json`` (written atomically) and a Markdown
table is printed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"

#: (label, controller, overrides): each row undoes one fix of the default law alone (the default
#: and the ``*_plain`` rows are the benchmark's own runs, docs/results/randomized_arm_100*)
ROWS = [
    ("g3 floor undone (sqrt_floor 0.1 bar)", "blf_dsc", {"sqrt_floor": 1e4}),
    ("anti-windup off", "blf_dsc", {"anti_windup": False}),
    ("theta_init: config", "blf_dsc", {"theta_init": "config"}),
    ("past_barrier: floor", "blf_dsc", {"past_barrier": "floor"}),
    ("virtual-control saturation only (barrier_z3: paper)", "blf_dsc", {"barrier_z3": "paper"}),
    ("barrier only (alpha2_bound: none)", "blf_dsc", {"alpha2_bound": "none"}),
    ("neither barrier nor saturation", "blf_dsc", {"barrier_z3": "paper", "alpha2_bound": "none"}),
    ("qlf_dob, anti-windup off", "qlf_dob", {"anti_windup": False}),
    ("qlf_dob, g3 floor undone", "qlf_dob", {"sqrt_floor": 1e4}),
]


def run_row(name: str, over: dict, preset: str, first: int, n: int) -> dict:
    """One harness run; returns the headline of ``name``."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "ehagym", "evaluate", "--env", "ehagym/HydraulicArm-v0",
               "--controllers", name, "--episodes", str(n), "--seed", str(first), "--out", tmp,
               "--set", f"env.randomize={preset}", "--set", "env.episode_length=3.0",
               "--workers", "2", "--no-plots", "--no-progress"]
        for k, v in over.items():
            cmd += ["--set", f"{name}.{k}={json.dumps(v) if not isinstance(v, str) else v}"]
        subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        summary = json.loads((Path(tmp) / "summary.json").read_text())
    s = summary["summaries"][name]
    head = dict(s["headline"])
    head["failures"] = [(f["seed"], f["failure"]["reason"], f["failure"]["t"], f["failure"]["actuator"])
                        for f in s["failures"] if f["feasible"]]
    return head


def main() -> None:  # noqa: D103
    preset = sys.argv[1]
    first, n = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (1000, 100)
    res = {"preset": preset, "seeds": [first, first + n - 1], "rows": []}
    print("| undone alone / added | feasible | failed (share) | abs(z1) >= k_c1, 0-0.5 s / t >= 0.5 s (%) "
          "| RMS error (mm) |\n|---|---|---|---|---|")
    for label, name, over in ROWS:
        h = run_row(name, over, preset, first, n)
        res["rows"].append({"label": label, "controller": name, "overrides": over, "headline": h})
        share = 100 * h["failed_feasible_share"]
        print(f"| {label} | {h['n_feasible']} | {h['n_failed_feasible']} ({share:.1f} %) "
              f"| {100 * h['z1_violation_fraction_start']:.2f} / {100 * h['z1_violation_fraction']:.2f} "
              f"| {1e3 * h['rmse']:.3f} |", flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"laws_ablation_{preset}_{first}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(res, indent=1))
    os.replace(tmp, path)


if __name__ == "__main__":
    main()
