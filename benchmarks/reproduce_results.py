"""Recompute every committed evaluation result and compare it with the file, value by value.

Each ``docs/results/*/summary.json`` is rerun with the arguments it records (env id, env settings,
seeds, controllers, their configs, the metric window) through :func:`ehagym.evaluation.runner.
evaluate` as a user runs it (default workers), and ``docs/results/table2.json`` through
:func:`ehagym.evaluation.reproduce.reproduce`. A value differs when it is not equal (floats
exactly, NaN equal to NaN); wall times are not compared, and a key the committed file does not
have (written by a newer harness, e.g. ``controller_counts``) is listed apart, not counted as a
difference; feasibility margins are counted apart (:func:`_classify`). Prints one JSON
report (differences per file, env steps, wall time) and writes it to
``--out``.

    python benchmarks/reproduce_results.py --out benchmarks/results/reproduce_results.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ehagym.evaluation.reproduce import reproduce  # noqa: E402
from ehagym.evaluation.runner import evaluate  # noqa: E402

SKIP = {"wall_time_s", "wall_time_trials_s", "wall_time_rescore_s", "wall_time_this_run_s", "n_computed",
        "n_reused"}


def diff(a: Any, b: Any, path: str = "", out: dict[str, list[str]] | None = None) -> dict[str, list[str]]:
    """Paths where the committed ``a`` and the recomputed ``b`` differ (``"differ"``) or ``b`` adds keys."""
    out = out if out is not None else {"differ": [], "added": []}
    if isinstance(a, dict) and isinstance(b, dict):
        for k in a:
            if k in SKIP:
                continue
            if k not in b:
                out["differ"].append(f"{path}/{k} (missing)")
            else:
                diff(a[k], b[k], f"{path}/{k}", out)
        out["added"] += [f"{path}/{k}" for k in b if k not in a and k not in SKIP]
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out["differ"].append(f"{path} (length {len(a)} vs {len(b)})")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            diff(x, y, f"{path}[{i}]", out)
    elif isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        pass
    elif a != b:
        out["differ"].append(f"{path}: {a!r} != {b!r}")
    return out


def _classify(differ: list[str]) -> dict[str, Any]:
    """The differences, the feasibility margins apart (with their largest relative difference).

    The feasibility margin is numpy's (vectorized transcendental functions, whose SIMD paths
    differ between CPUs in the last bits), not the integrators'.
    """
    fm = [d for d in differ if "feasibility_margin" in d]
    rel = 0.0
    for d in fm:
        try:
            a, b = (float(x) for x in d.rsplit(": ", 1)[1].split(" != "))
            rel = max(rel, abs(a - b) / max(abs(a), abs(b), 1e-300))
        except ValueError:
            rel = math.inf
    other = [d for d in differ if "feasibility_margin" not in d]
    return {"n_differ": len(differ), "n_differ_feasibility_margin": len(fm),
            "feasibility_margin_max_rel_diff": rel, "n_differ_other": len(other), "differ_other": other[:50],
            "differ_feasibility_margin_first": fm[:5]}


def rerun_summary(path: Path) -> tuple[dict[str, Any], int]:
    """The recomputed ``to_dict()`` of a committed summary and its env steps."""
    s = json.loads(path.read_text())
    win = s["window"]
    res = evaluate(s["controllers"], s["env_id"], s["seeds"], env_kwargs=s["env_kwargs"],
                   controller_configs=s.get("controller_configs") or None,
                   transient=win["transient_s"], t_end=win["t_end_s"])
    return json.loads(json.dumps(res.to_dict(), default=repr)), sum(e.n_steps for e in res.episodes)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=None)
    p.add_argument("--only", default=None, help="substring of the result folders to rerun")
    args = p.parse_args()
    t0 = time.perf_counter()
    report: dict[str, Any] = {"files": {}}
    steps_all = 0
    for path in sorted((ROOT / "docs" / "results").glob("*/summary.json")):
        if args.only and args.only not in str(path):
            continue
        t = time.perf_counter()
        new, steps = rerun_summary(path)
        d = diff(json.loads(path.read_text()), new)
        steps_all += steps
        added = sorted({k.split("]")[-1] for k in d["added"]})[:20]
        report["files"][str(path.relative_to(ROOT))] = {**_classify(d["differ"]), "added": added,
                                                        "env_steps": steps, "wall_s": time.perf_counter() - t}
        print(path.parent.name, len(d["differ"]), f"{time.perf_counter() - t:.1f} s", flush=True)
    if not args.only or "table2" in args.only:
        t = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            doc = reproduce(out=tmp, figures=False)["table"]
        d = diff(json.loads((ROOT / "docs" / "results" / "table2.json").read_text()), doc)
        report["files"]["docs/results/table2.json"] = {**_classify(d["differ"]),
                                                       "wall_s": time.perf_counter() - t}
        print("table2", len(d["differ"]), flush=True)
    report["env_steps"] = steps_all
    report["wall_s"] = time.perf_counter() - t0
    report["env_steps_per_s"] = steps_all / report["wall_s"]
    report["all_equal"] = all(f["n_differ"] == 0 for f in report["files"].values())
    report["all_equal_but_feasibility_margin"] = all(f["n_differ_other"] == 0
                                                     for f in report["files"].values())
    text = json.dumps(report, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0 if report["all_equal_but_feasibility_margin"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
