"""``ehagym tune``: one study of one controller in one sensor setting, and its outputs.

:func:`run_study` checks the arguments, the plants (:mod:`~ehagym.evaluation.tuning.plants`, seeds
outside the evaluation-seed registry, all feasible) and the box; runs the trials
(:func:`ehagym.evaluation.tuning.study.run_trials`), takes the winner
(:func:`ehagym.evaluation.tuning.selection.select_winner`) and writes the outputs.

One run at a time per ``out`` folder (:func:`ehagym.evaluation.lock.folder_lock`): a second
``tune`` on a folder whose study is running, ``--resume`` included, is refused and names the holder.

Output in ``out``: ``<controller>.journal`` (the Optuna journal storage: a later run with
``resume`` extends it), ``<controller>.yaml`` (the winner, loadable with
``ehagym.registry.make_controller(name, env, config=path)``) and ``<controller>.study.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from ehagym import registry
from ehagym.evaluation.lock import locks_folder
from ehagym.evaluation.metrics import SATURATION_LEVEL
from ehagym.evaluation.runner import atomic_write_text, make_env
from ehagym.evaluation.seeds import check_unregistered
from ehagym.evaluation.tuning.box import Box, config_from_params, load_box
from ehagym.evaluation.tuning.objective import Evaluator, TuneSettings, is_feasible, objective_doc
from ehagym.evaluation.tuning.plants import ENV_ID, SETTINGS, Plant, heldout_plants, training_plants
from ehagym.evaluation.tuning.selection import select_winner
from ehagym.evaluation.tuning.study import open_study, run_trials, sampler_doc, study_meta, trial_counts

__all__ = ["add_arguments", "run", "run_study"]


def _check_args(controller: str, setting: str, n_trials: int, workers: int, backend: str,
                seed: int = 0) -> None:
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    if controller not in registry.controller_names():
        raise ValueError(f"unknown controller {controller!r}; valid names are {registry.controller_names()}")
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; valid settings are {list(SETTINGS)}")
    if n_trials < 1:
        raise ValueError(f"--trials must be >= 1, got {n_trials}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if backend not in ("local", "ray"):
        raise ValueError(f"unknown backend {backend!r}; valid backends are ['local', 'ray']")


def _prepare_plants(ev: Evaluator, box: Box) -> tuple[list[Plant], list[Plant]]:
    """Training and held-out plants, checked: seeds disjoint, all feasible, the box buildable."""
    st = ev.settings
    train = training_plants(st.n_random, st.episode_length, st.corners)
    held = heldout_plants(st.rescore_plants, st.rescore_length)
    check_unregistered(**{"tuning seeds": [p.seed for p in train] + [p.seed for p in held]})
    # every plant must be feasible: an infeasible one would score every controller as failed
    for plants, length in ((train, st.episode_length), (held, st.rescore_length)):
        for p in plants:
            env = make_env(ENV_ID, ev.env_kwargs(p, length))
            _, info = env.reset(seed=p.seed)
            env.close()
            if not float(info["episode"]["feasibility_margin"]) > 0.0:
                raise ValueError(f"tuning plant {p.name} (seed {p.seed}) is infeasible")
    # a bad box point (unknown key, out of the config's range) raises here, before any worker starts
    probe = make_env(ENV_ID, ev.env_kwargs(train[0], st.episode_length))
    probe.reset(seed=train[0].seed)
    for pick in ("low", "high"):
        pt = {k: (d.choices[0] if hasattr(d, "choices") else getattr(d, pick))
              for k, d in box.distributions().items()}
        registry.make_controller(ev.controller, probe, config=config_from_params(ev.controller, pt))
    probe.close()
    return train, held


def _write_outputs(out: Path, controller: str, record: dict[str, Any], config: dict[str, Any]) -> None:
    head = (f"# {controller} tuned by `ehagym tune` (setting {record['setting']}, {record['n_trials']} "
            f"trials, seed {record['seed']}); study in {controller}.study.json\n")
    atomic_write_text(out / f"{controller}.yaml",
                      head + yaml.safe_dump({"controller": controller, **config}, sort_keys=False))
    atomic_write_text(out / f"{controller}.study.json", json.dumps(record, indent=1, allow_nan=False) + "\n")


@locks_folder("out", "ehagym tune")
def run_study(
    controller: str,
    setting: str,
    n_trials: int,
    seed: int,
    out: str | Path,
    *,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    resume: bool = False,
    settings: TuneSettings | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    box_path: str | Path | None = None,
) -> dict[str, Any]:
    """Run (or resume) a study and write its outputs into ``out``; return the ``study.json`` record.

    Parameters
    ----------
    controller : str
        Registered controller name whose factory declares a box (or give ``box_path``).
    setting : {"ideal", "encoder8bit", "bench"}
        Sensor preset of :mod:`ehagym.scenario.sensors`.
    n_trials : int
        Slots of the study (a resumed study may be extended).
    seed : int
        Seed of the sampler.
    out : path
        Output folder.
    workers : int
        Local worker processes (1: this process).
    backend : {"local", "ray"}
        Executor of the episodes.
    ray_address : str or None
        Ray cluster address.
    resume : bool
        Continue the study in ``out``.
    settings : TuneSettings, optional
        Objective and procedure settings.
    env_overrides : mapping, optional
        Extra env keyword arguments for every episode (part of the objective).
    progress : bool
        Show a tqdm bar.
    box_path : path, optional
        Search box YAML instead of the one the factory declares.
    """
    t_start = time.perf_counter()
    settings = settings or TuneSettings()
    env_overrides = dict(env_overrides or {})
    _check_args(controller, setting, n_trials, workers, backend, seed)
    box = load_box(controller, box_path)
    batch = settings.batch or workers
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ev = Evaluator(controller, setting, settings, workers, backend, ray_address, env_overrides)
    try:
        train, held = _prepare_plants(ev, box)
        meta = study_meta(controller, setting, seed, settings, box, env_overrides)
        meta["batch"] = batch
        storage_path = out / f"{controller}.journal"
        study = open_study(storage_path, f"{controller}-{setting}", meta, resume)
        done = run_trials(study, ev, box, train, n_trials, seed, batch, progress)
        t_rescore = time.perf_counter()
        rescore, winner, checks = select_winner(ev, box, done, n_trials, held)
        rescore_wall = time.perf_counter() - t_rescore
    finally:
        ev.close()

    trials_wall = float(study.user_attrs.get("wall_time_s", 0.0))
    record = {
        "controller": controller,
        "setting": setting,
        "env_id": ENV_ID,
        "n_trials": int(n_trials),
        "sampler": sampler_doc(settings, batch),
        "seed": int(seed),
        "objective": {"formula": objective_doc(settings), "settings": dataclasses.asdict(settings),
                      "env_overrides": env_overrides, "train_plants": [dataclasses.asdict(p) for p in train]},
        "box": box.to_dict(),
        "best_params": winner["params"],
        "best_value": float(winner["rescore_value"]),
        "best_train_value": float(winner["train_value"]),
        "best_slot": int(winner["slot"]),
        "winner_is_default": bool(winner.get("default", False)),
        "default": next(({"train_value": r["train_value"], "rescore_value": r["rescore_value"],
                          "failed_plants": r["failed_plants"], "params": r["params"]}
                         for r in rescore if r.get("default")), None),
        "edge_hits": [c for c in checks if c["verdict"] == "unexplained"],
        "edge_checks": checks,
        "structural_edges": box.structural_edges,
        "train_seeds": [p.seed for p in train],
        "heldout_seeds": [p.seed for p in held],
        "rescore": rescore,
        **trial_counts(study),
        "n_feasible_trials": sum(1 for sl, t in done.items() if sl < n_trials and is_feasible(t)),
        "limits": {"enabled": settings.limits, "saturation_share": settings.saturation_limit,
                   "saturation_level": SATURATION_LEVEL, "tv_V_per_s": settings.tv_limit},
        "wall_time_s": trials_wall + rescore_wall,
        "wall_time_trials_s": trials_wall,
        "wall_time_rescore_s": rescore_wall,
        "wall_time_this_run_s": time.perf_counter() - t_start,
        "storage": storage_path.name,
    }
    _write_outputs(out, controller, record, config_from_params(controller, winner["params"]))
    return record


# ---- command line -------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``ehagym tune``."""
    p.add_argument("--controller", required=True, help="law to tune (its declared box, or --box)")
    p.add_argument("--setting", required=True, choices=SETTINGS, help="sensor setting")
    p.add_argument("--trials", type=int, required=True, help="number of trials (slots)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampler (default 0)")
    p.add_argument("--out", required=True, help="output folder (storage, <controller>.yaml, .study.json)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--backend", choices=("local", "ray"), default="local", help="episode executor")
    p.add_argument("--ray-address", default=None, help="address of a running Ray cluster")
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    p.add_argument("--box", default=None, help="search box YAML (default: the one the law declares)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="tune.<setting> (fields of TuneSettings), env.<kwarg>, eval.transient (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``ehagym tune``."""
    from ehagym.envs.registration import env_kwarg_names
    from ehagym.spec import parse_overrides

    tune_keys = [f.name for f in dataclasses.fields(TuneSettings)]
    sections = {"env": env_kwarg_names(ENV_ID), "eval": ["transient"], "tune": tune_keys}
    d = parse_overrides(args.overrides, sections)
    env, tune = d.get("env", {}), dict(d.get("tune", {}))
    if "transient" in d.get("eval", {}):
        tune["transient"] = d["eval"]["transient"]
    settings = TuneSettings.from_dict(tune)
    rec = run_study(args.controller, args.setting, args.trials, args.seed, args.out,
                    workers=args.workers, backend=args.backend, ray_address=args.ray_address,
                    resume=args.resume, settings=settings, env_overrides=env,
                    progress=not args.no_progress, box_path=args.box)
    print(json.dumps({k: rec[k] for k in ("controller", "setting", "n_trials", "best_value", "best_params",
                                          "edge_hits", "wall_time_s")}, indent=1))
    print(f"wrote {Path(args.out) / (args.controller + '.yaml')} and {args.controller}.study.json")
    return 0
