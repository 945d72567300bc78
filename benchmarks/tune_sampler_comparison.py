"""Which sampler `ehagym tune` uses: TPE (multivariate) against CMA-ES, both from the default config.

Both studies run with the same objective, plants, box, seed, batch and budget, on ``blf_dsc``
(the largest box: 10 continuous dimensions and ``m_model``), setting ``ideal``::

    ehagym tune --controller blf_dsc --setting ideal --trials N --seed 0 --set tune.batch=2 \\
        --set tune.sampler=tpe --out benchmarks/results/tuning/sampler_comparison/tpe
    ehagym tune ... --set tune.sampler=cmaes --out benchmarks/results/tuning/sampler_comparison/cmaes

Usage: ``python benchmarks/tune_sampler_comparison.py [N]`` after both studies, prints and writes
``benchmarks/results/tuning/sampler_comparison/comparison.json``: per sampler the best training
``J`` after 10, 25, 50, ... slots, the number of slots below the default's ``J``, and, from each
``study.json``, the winner's held-out re-score against the default's.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ehagym.evaluation.runner import atomic_write_text
from ehagym.evaluation.tuning.objective import TuneSettings
from ehagym.evaluation.tuning.study import study_trials

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "tuning" / "sampler_comparison"
SAMPLERS = ("tpe", "cmaes")


def summary(n: int) -> dict:
    res: dict = {"controller": "blf_dsc", "setting": "ideal", "n_trials": n, "samplers": {}}
    for s in SAMPLERS:
        trials = study_trials(OUT / s, "blf_dsc", "ideal")
        vals = [trials[j][1] for j in range(n)]
        default = vals[0]
        best, curve = float("inf"), {}
        for j, v in enumerate(vals):
            best = min(best, v)
            if j + 1 in (10, 25, 50, 75, 100, 150, 200) or j + 1 == n:
                curve[str(j + 1)] = best
        rec = json.loads((OUT / s / "blf_dsc.study.json").read_text())
        res["samplers"][s] = {
            "best_train_after": curve,
            "default_train": default,
            "slots_below_default": sum(v < default for v in vals[1:]),
            "slots_failing_a_plant": sum(v >= TuneSettings().fail_cost for v in vals),
            "winner_slot": rec["best_slot"],
            "winner_train": rec["best_train_value"],
            "winner_held": rec["best_value"],
            "default_held": rec["default"]["rescore_value"],
            "winner_failed_held": next(r["failed_plants"] for r in rec["rescore"]
                                       if r["slot"] == rec["best_slot"]),
            "rescored": [{k: r[k] for k in ("slot", "train_value", "rescore_value", "failed_plants")}
                         for r in rec["rescore"]],
            "wall_time_s": rec["wall_time_s"],
        }
    return res


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    res = summary(n)
    atomic_write_text(OUT / "comparison.json", json.dumps(res, indent=1) + "\n")
    print(json.dumps(res, indent=1))
