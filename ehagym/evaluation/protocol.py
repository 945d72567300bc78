r"""The verdict protocol: restarted studies, a selection set, a final test nobody tuned on, a ranking.

``ehagym protocol --setting S`` compares controllers (default ``pi``, ``qlf_dob``, ``blf_dsc``) in
one sensor setting at equal effort, in three stages, each resumable and each writing under
``--out`` (default ``benchmarks/results/protocol/<setting>``):

``studies``
    Each controller is tuned by ``restarts`` independent Optuna studies (sampler seeds
    ``0 .. restarts - 1``, fresh, never resumed from one another), every one with the same trials,
    ``tune.batch``, objective and training plants (:data:`PROTOCOL_SETTINGS`: the nominal plant,
    the corners and draws over ``paper_bounds``, :data:`N_TRAIN` in all), the actuator limits as
    constraints of the search (:func:`ehagym.evaluation.tune.constraints`). Journals:
    ``<controller>/restart_<r>/<controller>.journal``.
``select``
    The best ``top_k`` feasible trials of every restart are re-scored on the selection set
    (:data:`N_SELECTION` feasible draws from :data:`SELECTION_SEED_BASE`); a restart's winner is its
    best there, the controller's winner the best restart winner. ``selection.json``.
``final``
    Each controller's winner runs once on the final test (:data:`N_FINAL` feasible draws from
    :data:`FINAL_SEED_BASE`, seeds no other result or test uses, registered as evaluation seeds);
    its per-plant values (``final/<controller>.json``) and the ranking rule
    (:mod:`ehagym.evaluation.verdicts`) give ``docs/results/verdicts/<setting>.json``.

The three plant sets are disjoint and checked (:func:`plant_sets`). Per-plant cost of the final
test: ``J_p = c_p + w_tv TV_p + w_pressure P_p`` (the objective's terms of one plant,
:func:`ehagym.evaluation.tune.plant_costs`; the worst-plant term of J is a property of a set and is
left out of the per-plant values the bootstrap resamples).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ehagym.evaluation import tune
from ehagym.evaluation.lock import folder_lock
from ehagym.evaluation.runner import atomic_write_text

__all__ = [
    "CONTROLLERS",
    "FINAL_SEED_BASE",
    "N_FINAL",
    "N_SELECTION",
    "N_TRAIN",
    "PROTOCOL_SETTINGS",
    "SELECTION_SEED_BASE",
    "add_arguments",
    "plant_sets",
    "run",
    "run_studies",
]

#: The controllers compared by default.
CONTROLLERS = ("pi", "qlf_dob", "blf_dsc")
#: Training plants of every study: nominal, the four corners and 27 ``paper_bounds`` draws.
N_TRAIN = 32
#: Plants of the selection set (the restarts' candidates are re-scored there; the winner is taken there).
N_SELECTION = 96
#: Plants of the final test.
N_FINAL = 200
#: First seed of the selection set (feasible ``paper_bounds`` draws from here on).
SELECTION_SEED_BASE = 2_000_000
#: First seed of the final test.
FINAL_SEED_BASE = tune.EVALUATION_SEEDS["protocol_final"].start
#: Restarts and trials of a restart.
RESTARTS, TRIALS = 5, 200
#: The study settings of the protocol (everything else as :class:`ehagym.evaluation.tune.TuneSettings`).
PROTOCOL_SETTINGS: dict[str, Any] = {
    "n_random": N_TRAIN - 1 - len(tune.CORNERS), "batch": 8, "limits": True, "top_k": 3,
    "rescore_plants": N_SELECTION, "rescore_length": 3.0,
}


def settings(overrides: Mapping[str, Any] | None = None) -> tune.TuneSettings:
    """The protocol's :class:`~ehagym.evaluation.tune.TuneSettings` (``overrides`` on top)."""
    return tune.TuneSettings.from_dict({**PROTOCOL_SETTINGS, **dict(overrides or {})})


def plant_sets(st: tune.TuneSettings, n_final: int = N_FINAL) -> dict[str, list[tune.Plant]]:
    """The training, selection and final plants, checked disjoint and outside every other use.

    Raises
    ------
    ValueError
        If two sets share a seed, or a training or selection seed is an evaluation seed.
    """
    train = tune.training_plants(st.n_random, st.episode_length, st.corners)
    select = tune._feasible_random(SELECTION_SEED_BASE, st.rescore_plants, st.rescore_length)
    final = tune._feasible_random(FINAL_SEED_BASE, n_final, st.rescore_length)
    sets = {"train": train, "selection": select, "final": final}
    seeds = {k: {p.seed for p in v} for k, v in sets.items()}
    for a, b in (("train", "selection"), ("train", "final"), ("selection", "final")):
        common = seeds[a] & seeds[b]
        if common:
            raise ValueError(f"protocol plant sets {a} and {b} share seeds {sorted(common)[:5]}")
    tune.check_seeds_disjoint(seeds["train"] | seeds["selection"])
    if not seeds["final"] <= set(tune.EVALUATION_SEEDS["protocol_final"]):
        raise ValueError("the final test's seeds must lie in the registered range 'protocol_final'")
    return sets


def _restart_dir(out: Path, controller: str, r: int) -> Path:
    return out / controller / f"restart_{r}"


def run_studies(setting: str, out: str | Path, *, controllers: Sequence[str] = CONTROLLERS,
                restarts: int = RESTARTS, n_trials: int = TRIALS, workers: int = 1,
                overrides: Mapping[str, Any] | None = None, progress: bool = False) -> dict[str, Any]:
    """Stage ``studies``: ``restarts`` fresh studies per controller (resumes the unfinished ones).

    Returns ``{controller: [{"seed", "journal", "n_complete", "wall_time_s"}]}`` and writes it to
    ``studies.json``.
    """
    out = Path(out)
    st = settings(overrides)
    if st.sampler != "tpe" or not st.limits:
        raise ValueError("the protocol searches with TPE and the actuator limits as constraints")
    sets = plant_sets(st)
    train = sets["train"]
    doc: dict[str, Any] = {"setting": setting, "restarts": restarts, "trials_per_restart": n_trials,
                           "batch": st.batch, "settings": dataclasses.asdict(st), "studies": {}}
    for controller in controllers:
        box = tune.load_box(controller)
        ev = tune._Evaluator(controller, setting, st, workers, "local", None, {})
        try:
            rows = []
            for r in range(restarts):
                d = _restart_dir(out, controller, r)
                d.mkdir(parents=True, exist_ok=True)
                with folder_lock(d, "ehagym protocol"):
                    journal = d / f"{controller}.journal"
                    meta = tune._meta(controller, setting, r, st, box, {})
                    meta["batch"] = st.batch
                    study = tune._open_study(journal, f"{controller}-{setting}", meta, journal.exists())
                    t0 = time.perf_counter()
                    done = tune._run_trials(study, ev, box, train, n_trials, r, st.batch, progress)
                    rows.append({"seed": r, "journal": str(journal.relative_to(out)),
                                 "n_complete": len(done), "n_feasible": sum(tune.is_feasible(t)
                                                                          for t in done.values()),
                                 "wall_time_s": float(study.user_attrs.get("wall_time_s", 0.0)),
                                 "wall_time_this_run_s": time.perf_counter() - t0})
                print(f"{setting} {controller} restart {r}: {len(done)} trials", flush=True)
            doc["studies"][controller] = rows
        finally:
            ev.close()
    doc["train_seeds"] = [p.seed for p in train]
    atomic_write_text(out / "studies.json", json.dumps(doc, indent=1) + "\n")
    return doc


# ---- command line -------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``ehagym protocol``."""
    p.add_argument("--setting", required=True, choices=tune.SETTINGS)
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    p.add_argument("--stage", choices=("studies", "select", "final", "all"), default="all")
    p.add_argument("--restarts", type=int, default=RESTARTS)
    p.add_argument("--trials", type=int, default=TRIALS)
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per CPU)")
    p.add_argument("--out", type=Path, default=None,
                   help="folder of the studies (default benchmarks/results/protocol/<setting>)")
    p.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    """Run ``ehagym protocol``."""
    import os

    out = args.out or Path("benchmarks/results/protocol") / args.setting
    workers = args.workers or os.cpu_count() or 1
    ctrls = [c for c in args.controllers.split(",") if c]
    if args.stage in ("studies", "all"):
        run_studies(args.setting, out, controllers=ctrls, restarts=args.restarts, n_trials=args.trials,
                    workers=workers, progress=not args.no_progress)
    return 0
