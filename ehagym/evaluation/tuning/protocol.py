r"""The verdict protocol: restarted studies, a selection set, a final test nobody tuned on, a ranking.

``ehagym protocol --setting S`` compares controllers (default ``pi``, ``qlf_dob``, ``blf_dsc``) in
one sensor setting at equal effort, in three stages, each resumable and each writing under
``--out`` (default ``benchmarks/results/protocol/<setting>``):

``studies``
    Each controller is tuned by ``restarts`` independent Optuna studies (sampler seeds
    ``0 .. restarts - 1``, fresh, never resumed from one another), every one with the same trials,
    ``tune.batch``, objective and training plants (:data:`PROTOCOL_SETTINGS`: the nominal plant,
    the corners and draws over ``paper_bounds``, :data:`N_TRAIN` in all), the actuator limits as
    constraints of the search (:func:`ehagym.evaluation.tuning.objective.constraints`). Journals:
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
``promote``
    A winner within the actuator limits on every final plant it finished is written to
    ``--promote-to`` (default ``configs/controllers/tuned/<setting>``, the shipped tuned configs) as
    ``<controller>.yaml``; a winner above them is not promoted, and a config of that controller left
    there by an earlier run is removed. The verdict file records either (``promoted``, or
    ``not_promoted`` with the reason).

The three plant sets are disjoint and checked (:func:`plant_sets`). Per-plant cost of the final
test: ``J_p = c_p + w_tv TV_p + w_pressure P_p`` (the objective's terms of one plant,
:func:`ehagym.evaluation.tuning.objective.plant_costs`; the worst-plant term of J is a property of a
set and is left out of the per-plant values the bootstrap resamples).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ehagym.evaluation.lock import folder_lock
from ehagym.evaluation.runner import atomic_write_text
from ehagym.evaluation.seeds import EVALUATION_SEEDS, check_unregistered
from ehagym.evaluation.tuning.box import config_from_params, load_box
from ehagym.evaluation.tuning.objective import (
    Evaluator,
    TuneSettings,
    constraints,
    is_feasible,
    objective_doc,
    score,
)
from ehagym.evaluation.tuning.plants import CORNERS, SETTINGS, Plant, feasible_random, training_plants
from ehagym.evaluation.tuning.study import journal_storage, open_study, run_trials, study_meta

__all__ = [
    "CONTROLLERS",
    "FINAL_SEED_BASE",
    "N_FINAL",
    "N_SELECTION",
    "N_TRAIN",
    "PROTOCOL_SETTINGS",
    "SELECTION_SEED_BASE",
    "add_arguments",
    "per_plant_cost",
    "plant_sets",
    "run",
    "run_final",
    "run_promote",
    "run_selection",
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
FINAL_SEED_BASE = EVALUATION_SEEDS["protocol_final"].start
#: Restarts and trials of a restart.
RESTARTS, TRIALS = 5, 200
#: Settings whose committed verdict was made with a smaller budget than ``RESTARTS x TRIALS``
#: (restarts, trials per restart), equal for every controller of the setting: ``bench_real``'s
#: plants step about 1.5x slower, and its verdict was run in the time a session had.
REDUCED_BUDGETS: dict[str, tuple[int, int]] = {"bench_real": (3, 100)}
#: The study settings of the protocol (everything else as
#: :class:`ehagym.evaluation.tuning.objective.TuneSettings`).
PROTOCOL_SETTINGS: dict[str, Any] = {
    "n_random": N_TRAIN - 1 - len(CORNERS), "batch": 8, "limits": True, "top_k": 3,
    "rescore_plants": N_SELECTION, "rescore_length": 3.0,
}


def settings(overrides: Mapping[str, Any] | None = None) -> TuneSettings:
    """The protocol's :class:`~ehagym.evaluation.tuning.objective.TuneSettings` (``overrides`` on top)."""
    return TuneSettings.from_dict({**PROTOCOL_SETTINGS, **dict(overrides or {})})


def plant_sets(st: TuneSettings, n_final: int = N_FINAL) -> dict[str, list[Plant]]:
    """The training, selection and final plants, checked disjoint and outside every other use.

    Raises
    ------
    ValueError
        If two sets share a seed, or a training or selection seed is an evaluation seed.
    """
    train = training_plants(st.n_random, st.episode_length, st.corners)
    select = feasible_random(SELECTION_SEED_BASE, st.rescore_plants, st.rescore_length)
    final = feasible_random(FINAL_SEED_BASE, n_final, st.rescore_length)
    sets = {"train": train, "selection": select, "final": final}
    seeds = {k: {p.seed for p in v} for k, v in sets.items()}
    for a, b in (("train", "selection"), ("train", "final"), ("selection", "final")):
        common = seeds[a] & seeds[b]
        if common:
            raise ValueError(f"protocol plant sets {a} and {b} share seeds {sorted(common)[:5]}")
    check_unregistered(**{"tuning seeds": seeds["train"] | seeds["selection"]})
    if not seeds["final"] <= set(EVALUATION_SEEDS["protocol_final"]):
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
        box = load_box(controller)
        ev = Evaluator(controller, setting, st, workers, "local", None, {})
        try:
            rows = []
            for r in range(restarts):
                d = _restart_dir(out, controller, r)
                d.mkdir(parents=True, exist_ok=True)
                with folder_lock(d, "ehagym protocol"):
                    journal = d / f"{controller}.journal"
                    meta = study_meta(controller, setting, r, st, box, {})
                    meta["batch"] = st.batch
                    study = open_study(journal, f"{controller}-{setting}", meta, journal.exists())
                    t0 = time.perf_counter()
                    done = run_trials(study, ev, box, train, n_trials, r, st.batch, progress)
                    rows.append({"seed": r, "journal": str(journal.relative_to(out)),
                                 "n_complete": len(done), "n_feasible": sum(is_feasible(t)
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


def _load_trials(journal: Path, controller: str, setting: str) -> dict[int, Any]:
    import warnings

    import optuna

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.load_study(study_name=f"{controller}-{setting}", storage=journal_storage(journal))
    return {int(t.user_attrs["slot"]): t for t in study.get_trials(deepcopy=False)
            if t.state.name == "COMPLETE"}


def per_plant_cost(c: Mapping[str, Any], st: TuneSettings) -> float:
    """One plant's share of J: ``c_p + w_tv TV_p + w_pressure P_p`` (the objective's terms of a plant)."""
    return float(c["cost"] + st.w_tv * c["tv"] + st.w_pressure * c["pressure"])


def run_selection(setting: str, out: str | Path, *, controllers: Sequence[str] = CONTROLLERS,
                  restarts: int = RESTARTS, n_trials: int = TRIALS, workers: int = 1,
                  overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Stage ``select``: each restart's best ``top_k`` feasible trials re-scored on the selection set.

    A restart's winner is its best candidate there, the controller's winner the best restart
    winner; the winner's config goes to ``<controller>/winner.yaml``. Writes ``selection.json``.

    Raises
    ------
    ValueError
        If a restart is not complete (``n_trials`` trials).
    """
    out = Path(out)
    st = settings(overrides)
    sets = plant_sets(st)
    select = sets["selection"]
    doc: dict[str, Any] = {"setting": setting, "selection_seeds": [p.seed for p in select], "controllers": {}}
    for controller in controllers:
        cands: dict[str, tuple[int, Any]] = {}
        for r in range(restarts):
            journal = _restart_dir(out, controller, r) / f"{controller}.journal"
            trials = _load_trials(journal, controller, setting)
            missing = [s for s in range(n_trials) if s not in trials]
            if missing:
                raise ValueError(f"{controller} restart {r}: {len(missing)} of {n_trials} trials missing; "
                                 "run the studies stage first")
            pool = [trials[s] for s in range(n_trials)]
            feasible = [t for t in pool if is_feasible(t)]
            for t in sorted(feasible or pool, key=lambda t: (t.value, t.user_attrs["slot"]))[: st.top_k]:
                cands[f"r{r}_slot_{t.user_attrs['slot']}"] = (r, t)
        ev = Evaluator(controller, setting, st, workers, "local", None, {})
        try:
            configs = {k: config_from_params(controller, t.params) for k, (_, t) in cands.items()}
            scores = ev.run(configs, select, st.rescore_length)
            rows = []
            for r in range(restarts):
                mine = [(k, t) for k, (rr, t) in cands.items() if rr == r]
                entries = [{"slot": int(t.user_attrs["slot"]), "train_J": float(t.value),
                            "train_feasible": is_feasible(t), "selection_J": float(scores[k]),
                            "selection_constraints": constraints(ev.last_costs[k], st),
                            "selection_failed": sum(c["failed"] for c in ev.last_costs[k]),
                            "params": dict(t.params)} for k, t in mine]
                best = min(entries, key=lambda e: (e["selection_J"], e["slot"]))
                rows.append({"seed": r, **best, "candidates": entries})
        finally:
            ev.close()
        win = min(rows, key=lambda e: (e["selection_J"], e["seed"]))
        cfg = config_from_params(controller, win["params"])
        head = (f"# {controller}: the verdict protocol's winner in setting {setting} (restart {win['seed']}, "
                f"slot {win['slot']}; {restarts} restarts x {n_trials} trials; selection J "
                f"{win['selection_J']:.6g} on {len(select)} plants)\n")
        atomic_write_text(out / controller / "winner.yaml",
                          head + yaml.safe_dump({"controller": controller, **cfg}, sort_keys=False))
        winner = {"seed": win["seed"], "slot": win["slot"], "params": win["params"]}
        doc["controllers"][controller] = {"restarts": rows, "winner": winner}
        print(f"{setting} {controller}: selection J of the restart winners "
              f"{[round(r['selection_J'], 4) for r in rows]}", flush=True)
    atomic_write_text(out / "selection.json", json.dumps(doc, indent=1) + "\n")
    return doc


#: Per-actuator values of the per-plant files: their key and the :class:`ActuatorMetrics` field.
_FINAL_KEYS = {"rmse": "rmse", "e_max": "e_max", "sigma_e": "sigma_e", "saturation_share": "saturation_share",
               "tv": "u_total_variation", "x3bar_violation_share": "x3bar_violation_fraction"}


def _row(r: Any, key: str, n_act: int = 2) -> list[float]:
    """One plant's values of ``key`` per actuator (NaN where the episode failed)."""
    if r.status != "ok" or not r.actuators:
        return [float("nan")] * n_act
    return [float(getattr(a, key)) for a in r.actuators]


def _limits_on(pp: Any, st: TuneSettings) -> dict[str, Any]:
    """The winner's largest saturation share and TV(u) on the final plants it finished, and the limits'."""
    fin = ~pp.failed
    sat_p, tv_p = pp.actuator["saturation_share"][fin], pp.actuator["tv"][fin]
    sat = float(np.max(sat_p)) if fin.any() else 0.0
    tv = float(np.max(tv_p)) if fin.any() else 0.0
    above = (sat_p > st.saturation_limit).any(axis=1) | (tv_p > st.tv_limit).any(axis=1)
    return {"max_saturation_share": sat, "max_tv_V_per_s": tv, "plants_above": int(np.sum(above)),
            "within": bool(sat <= st.saturation_limit and tv <= st.tv_limit)}


def run_final(setting: str, out: str | Path, verdict_dir: str | Path, *,
              controllers: Sequence[str] = CONTROLLERS, workers: int = 1,
              overrides: Mapping[str, Any] | None = None, n_final: int = N_FINAL,
              resample_seed: int = 0) -> dict[str, Any]:
    """Stage ``final``: the winners on the final test, their per-plant values and the verdict file."""
    from ehagym.evaluation import verdicts

    out, verdict_dir = Path(out), Path(verdict_dir)
    st = settings(overrides)
    sets = plant_sets(st, n_final)
    final = sets["final"]
    sel = json.loads((out / "selection.json").read_text())
    per_plant: dict[str, verdicts.PerPlant] = {}
    ctrls: dict[str, Any] = {}
    for controller in controllers:
        rec = sel["controllers"][controller]
        ev = Evaluator(controller, setting, st, workers, "local", None, {})
        try:
            ev.run({"final": config_from_params(controller, rec["winner"]["params"])}, final,
                   st.rescore_length)
        finally:
            ev.close()
        costs, results = ev.last_costs["final"], ev.last_results["final"]
        pp = verdicts.PerPlant(
            seeds=np.array([p.seed for p in final], dtype=np.int64), feasible=np.ones(len(final), dtype=bool),
            failed=np.array([r.status != "ok" for r in results]),
            J=np.array([per_plant_cost(c, st) for c in costs]),
            actuator={k: np.array([_row(r, m) for r in results]) for k, m in _FINAL_KEYS.items()},
            controller=controller, setting=setting)
        per_plant[controller] = pp
        path = verdict_dir / setting / f"{controller}.json"
        verdicts.save_per_plant(pp, path)
        ctrls[controller] = {"config": f"config:{out / controller / 'winner.yaml'}",
                             "restarts": [{"seed": r["seed"], "selection_J": r["selection_J"],
                                           "slot": r["slot"], "train_J": r["train_J"]}
                                          for r in rec["restarts"]],
                             "per_plant": str(path), "final_J_of_set": float(score(costs, st)),
                             "limits_on_final": _limits_on(pp, st),
                             "failed_reasons": sorted({str(c.get("reason")) for c in costs if c["failed"]})}
    protocol = {"restarts": len(next(iter(ctrls.values()))["restarts"]),
                "trials_per_restart": json.loads((out / "studies.json").read_text())["trials_per_restart"]
                if (out / "studies.json").is_file() else None,
                "batch": st.batch, "train_seeds": [p.seed for p in sets["train"]],
                "selection_seeds": [p.seed for p in sets["selection"]],
                "final_seeds": [p.seed for p in final],
                "limits": {"saturation_share": st.saturation_limit, "saturation_level": 0.99,
                           "tv_V_per_s": st.tv_limit},
                "objective": objective_doc(st), "per_plant_J": "c_p + w_tv TV_p + w_pressure P_p"}
    doc = verdicts.build_verdict(setting, protocol, ctrls, per_plant, seed=resample_seed)
    verdicts.save_verdict(doc, verdict_dir / f"{setting}.json")
    return doc


def run_promote(setting: str, out: str | Path, verdict_dir: str | Path, promote_to: str | Path,
                *, controllers: Sequence[str] = CONTROLLERS) -> dict[str, Any]:
    """Stage ``promote``: the winners within the limits on the final test become the shipped configs."""
    from ehagym.evaluation import verdicts

    out, promote_to = Path(out), Path(promote_to)
    path = Path(verdict_dir) / f"{setting}.json"
    doc = verdicts.load_verdict(path)
    promote_to.mkdir(parents=True, exist_ok=True)
    for controller in controllers:
        c = doc["controllers"][controller]
        c.pop("promoted", None)
        c.pop("not_promoted", None)
        lim = c["limits_on_final"]
        target = promote_to / f"{controller}.yaml"
        if lim["within"]:
            text = (out / controller / "winner.yaml").read_text(encoding="utf-8")
            atomic_write_text(target, text)
            c["promoted"] = f"config:controllers/tuned/{setting}/{controller}.yaml"
        else:
            target.unlink(missing_ok=True)
            c["not_promoted"] = (
                f"above the actuator limits on {lim['plants_above']} of the final plants it finished "
                f"(largest saturation share {lim['max_saturation_share']:.3g}, largest TV(u) "
                f"{lim['max_tv_V_per_s']:.4g} V/s)")
        print(f"{setting} {controller}: " + (f"promoted to {target}" if lim["within"]
                                              else f"not promoted: {c['not_promoted']}"), flush=True)
    verdicts.save_verdict(doc, path)
    return doc


# ---- command line -------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``ehagym protocol``."""
    p.add_argument("--setting", required=True, choices=SETTINGS)
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    p.add_argument("--stage", choices=("studies", "select", "final", "promote", "all"), default="all")
    p.add_argument("--restarts", type=int, default=RESTARTS)
    p.add_argument("--trials", type=int, default=TRIALS)
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per CPU)")
    p.add_argument("--out", type=Path, default=None,
                   help="folder of the studies (default benchmarks/results/protocol/<setting>)")
    p.add_argument("--verdicts", type=Path, default=Path("docs/results/verdicts"),
                   help="folder of the verdict files and their per-plant values")
    p.add_argument("--promote-to", type=Path, default=None,
                   help="folder of the promoted configs (default configs/controllers/tuned/<setting>)")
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
    if args.stage in ("select", "all"):
        run_selection(args.setting, out, controllers=ctrls, restarts=args.restarts, n_trials=args.trials,
                      workers=workers)
    if args.stage in ("final", "all"):
        run_final(args.setting, out, args.verdicts, controllers=ctrls, workers=workers)
    if args.stage in ("promote", "all"):
        run_promote(args.setting, out, args.verdicts,
                    args.promote_to or Path("configs/controllers/tuned") / args.setting, controllers=ctrls)
    return 0
