r"""Optuna studies: seeded slots, ask/tell in batches, journal storage, resume after a kill.

Reproducibility
---------------
Trials are handled by *slot* (0, 1, ..., ``n_trials - 1``) in fixed batches of ``batch`` slots:
a batch is asked in slot order, its episodes run in parallel, and its trials are told in slot
order. The parameters of slot ``j`` are drawn by a TPE sampler seeded with ``(seed, j)`` that sees
the trials told before the batch (and, as constant-liar RUNNING trials, the slots of the batch
asked before ``j``). So the parameters and values of every slot depend only on the seed, the box,
the objective and ``batch`` -- not on the number of workers or the backend.

``--resume`` after a crash or ``kill -9``: RUNNING trials left by the dead process are marked
FAIL (user attribute ``stale``); their slots are asked again with the parameters they had (stored
at ask time), and the slots never asked are drawn as above. The resumed study then holds the same
slot -> (parameters, value) as an uninterrupted one, bit for bit on the same machine; only Optuna's
trial numbers differ (the FAIL trials keep theirs). This holds wherever the kill lands (asking,
evaluating or telling a batch), since all slots of a batch are asked before any is told. A kill
while a record was being appended leaves a torn last line in the journal: it is dropped (with a
warning) before the study is opened, and the trial it belonged to is asked again as above.
``study.json`` counts the trials that failed (``n_failed_trials``) apart from the stale slots a
resume asked again (``n_stale_trials``).
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ehagym.evaluation.tuning.box import Box, config_from_params, default_params
from ehagym.evaluation.tuning.objective import Evaluator, TuneSettings, constraints
from ehagym.evaluation.tuning.plants import Plant

__all__ = ["ask_slot", "journal_storage", "open_study", "run_trials", "sampler_doc", "study_meta",
           "study_trials", "trial_counts"]


def _trial_constraints(trial: Any) -> list[float]:
    """Optuna's ``constraints_func`` (Optuna < 5): the constraints stored with the trial at tell time."""
    return list(trial.user_attrs.get("constraints", [0.0, 0.0]))


def _set_constraints(trial: Any, values: Sequence[float]) -> None:
    """Give a trial its constraints before it is told (``Trial.set_constraint`` where Optuna has it)."""
    trial.set_user_attr("constraints", [float(v) for v in values])
    if hasattr(trial, "set_constraint"):
        for name, v in zip(("saturation", "tv"), values, strict=True):
            trial.set_constraint(name, float(v))


def _constraints_func(settings: TuneSettings) -> Any:
    """The TPE sampler's ``constraints_func``: needed only where trials carry no constraints of their own."""
    import optuna

    if not settings.limits or hasattr(optuna.trial.Trial, "set_constraint"):
        return None
    return _trial_constraints


def _slot_seed(seed: int, slot: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(slot)]).generate_state(1)[0])


def _sampler(seed: int, slot: int, settings: TuneSettings, fixed: Mapping[str, Any] | None,
             x0: Mapping[str, Any] | None = None) -> Any:
    """The sampler of ``slot``: seeded with ``(seed, slot)``; ``fixed`` parameters are kept as given.

    ``cmaes``: CMA-ES on the continuous dimensions from ``x0`` (the default config), Optuna's
    default step ``sigma0`` (a sixth of the narrowest log range), the categorical dimensions by a
    univariate TPE of the same seed.
    """
    import optuna

    slot_seed = _slot_seed(seed, slot)
    if settings.sampler == "cmaes":
        if x0 is None:
            raise ValueError("tune.sampler=cmaes needs the default config as x0")
        with warnings.catch_warnings():  # x0 is deprecated in optuna 4.9 (kept up to 6.0)
            warnings.simplefilter("ignore", FutureWarning)
            base = optuna.samplers.CmaEsSampler(
                x0={k: v for k, v in x0.items() if not isinstance(v, str)}, seed=slot_seed,
                independent_sampler=optuna.samplers.TPESampler(seed=slot_seed,
                                                               n_startup_trials=settings.n_startup),
                warn_independent_sampling=False)
    else:
        base = optuna.samplers.TPESampler(seed=slot_seed, n_startup_trials=settings.n_startup,
                                          multivariate=True, constant_liar=True,
                                          constraints_func=_constraints_func(settings))
    if fixed:
        return optuna.samplers.PartialFixedSampler(dict(fixed), base)
    return base


def ask_slot(study: Any, slot: int, seed: int, settings: TuneSettings, dists: Mapping[str, Any],
             fixed: Mapping[str, Any] | None = None, x0: Mapping[str, Any] | None = None) -> Any:
    """Ask the trial of ``slot`` (its stored parameters when ``fixed``)."""
    study.sampler = _sampler(seed, slot, settings, fixed, x0)
    trial = study.ask(fixed_distributions=dict(dists))
    trial.set_user_attr("slot", int(slot))
    return trial


def journal_storage(path: Path) -> Any:
    """Optuna's journal storage on the file ``path`` (appends, so a killed run loses one record at most)."""
    import optuna
    from optuna.storages.journal import JournalFileBackend

    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


def study_meta(controller: str, setting: str, seed: int, settings: TuneSettings, box: Box,
               env_overrides: Mapping[str, Any]) -> dict[str, Any]:
    """What a study is made with (stored with it; a resume must match it, :func:`open_study`)."""
    return {"controller": controller, "setting": setting, "seed": int(seed),
            "settings": dataclasses.asdict(settings), "box": box.to_dict(),
            "env_overrides": dict(env_overrides)}


def _drop_torn_record(path: Path) -> None:
    """Cut a torn last record (no line end, or not JSON) off the journal ``path``, with a warning.

    Only the run that holds the folder's lock may call this (a live writer's record is not torn).
    """
    if not path.is_file():
        return
    data = path.read_bytes()
    end = len(data)
    if not data.endswith(b"\n"):
        end = data.rfind(b"\n") + 1
    else:
        start = data.rfind(b"\n", 0, end - 1) + 1
        try:
            json.loads(data[start:end])
        except ValueError:
            end = start
    if end == len(data):
        return
    warnings.warn(f"{path}: dropped a torn last record ({len(data) - end} bytes, left by a run killed while "
                  "writing it); the study goes on without it", stacklevel=2)
    with open(path, "r+b") as fh:
        fh.truncate(end)


def open_study(path: Path, name: str, meta: Mapping[str, Any], resume: bool) -> Any:
    """Create the study ``name`` in the journal ``path``, or with ``resume`` load it and check its ``meta``.

    Raises
    ------
    ValueError
        A fresh study on an existing journal, a resume without one, or a resume whose study was
        made with other settings (a settings field added since matches at its default).
    """
    import optuna

    if path.exists() and not resume:
        raise ValueError(f"{path} exists: pass --resume to continue that study, or choose another --out")
    if resume and not path.is_file():
        raise ValueError(f"--resume: there is no study to continue in {path.parent} ({path.name} does not "
                         "exist); run without --resume to start one")
    _drop_torn_record(path)
    storage = journal_storage(path)
    if resume and path.exists():
        try:
            study = optuna.load_study(study_name=name, storage=storage)
        except KeyError:
            raise ValueError(f"--resume: {path} holds no study named {name!r}; run without --resume (and "
                             "another --out) to start one") from None
        old = json.loads(json.dumps(study.user_attrs.get("meta")))
        new = json.loads(json.dumps(meta))
        if "limits" not in old.get("settings", {"limits": None}) and new["settings"].get("limits"):
            raise ValueError(f"--resume: the study in {path} was made without actuator limits; continue it "
                             "with --set tune.limits=false")
        # a settings field added since the study was made matches when it keeps its default, or the
        # value that reproduces the study's procedure (no limits: the limits' values do not matter)
        defaults = dataclasses.asdict(TuneSettings())
        legacy = {"limits": False}
        for k in set(new["settings"]) - set(old.get("settings", {})):
            unused = k in ("saturation_limit", "tv_limit") and not new["settings"].get("limits")
            if unused or new["settings"][k] == defaults[k] or legacy.get(k, object()) == new["settings"][k]:
                del new["settings"][k]
        # batch 0 means "the workers": what counts is the batch the slots were asked in
        for m in (old, new):
            if m.get("settings", {}).get("batch") == 0 and "batch" in m:
                m["settings"]["batch"] = m["batch"]
        if old != new:
            raise ValueError(f"--resume: the study in {path} was made with other settings "
                             f"({old}); this run has {dict(meta)}")
        return study
    study = optuna.create_study(study_name=name, storage=storage, direction="minimize")
    study.set_user_attr("meta", json.loads(json.dumps(meta)))
    study.set_user_attr("wall_time_s", 0.0)
    return study


def _slots(study: Any) -> tuple[dict[int, Any], dict[int, dict[str, Any]]]:
    """Mark stale RUNNING trials FAIL; return ``{slot: complete trial}`` and ``{slot: stale params}``."""
    from optuna.trial import TrialState

    done: dict[int, Any] = {}
    stale: dict[int, dict[str, Any]] = {}
    storage = study._storage
    for t in study.get_trials(deepcopy=False):
        slot = t.user_attrs.get("slot")
        if t.state == TrialState.RUNNING:  # left by a dead process (one study runs at a time)
            storage.set_trial_user_attr(t._trial_id, "stale", True)
            storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            if slot is not None and t.params and len(t.params) == len(t.distributions):
                stale[int(slot)] = dict(t.params)
        elif t.state == TrialState.COMPLETE and slot is not None:
            done[int(slot)] = t
    for s in done:
        stale.pop(s, None)
    return done, stale


def run_trials(study: Any, ev: Evaluator, box: Box, train: Sequence[Plant], n_trials: int, seed: int,
               batch: int, progress: bool) -> dict[int, Any]:
    """Ask, evaluate and tell the missing slots ``< n_trials`` batch by batch; ``{slot: trial}``."""
    import optuna

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    dists = box.distributions()
    done, stale = _slots(study)
    x0 = default_params(ev.controller, box) if ev.settings.warm_start else None
    if x0 is not None and 0 not in stale:
        stale[0] = x0
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_trials, initial=len([s for s in done if s < n_trials]),
                   desc=f"tune {ev.controller} ({ev.setting})", unit="trial", disable=None)
    try:
        for b in range(-(-n_trials // batch)):
            slots = [j for j in range(b * batch, min((b + 1) * batch, n_trials)) if j not in done]
            if not slots:
                continue
            t_batch = time.perf_counter()
            trials = {j: ask_slot(study, j, seed, ev.settings, dists, stale.get(j), x0) for j in slots}
            configs = {f"slot_{j}": config_from_params(ev.controller, t.params) for j, t in trials.items()}
            values = ev.run(configs, train, ev.settings.episode_length)
            for j in slots:  # told in slot order
                t = trials[j]
                costs = ev.last_costs[f"slot_{j}"]
                t.set_user_attr("plant_costs", [round(c["cost"], 9) for c in costs])
                t.set_user_attr("failed_plants", [p.name for p, c in zip(train, costs, strict=True)
                                                  if c["failed"]])
                if ev.settings.limits:
                    _set_constraints(t, constraints(costs, ev.settings))
                done[j] = study.tell(t, values[f"slot_{j}"])
            study.set_user_attr("wall_time_s", float(study.user_attrs.get("wall_time_s", 0.0))
                                + time.perf_counter() - t_batch)
            if bar is not None:
                bar.update(len(slots))
                bar.set_postfix(best=f"{min(t.value for t in done.values()):.4g}")
    finally:
        if bar is not None:
            bar.close()
    return done


def trial_counts(study: Any) -> dict[str, int]:
    """``n_failed_trials`` (trials that failed) and ``n_stale_trials`` (a killed run's slots, asked again)."""
    trials = study.get_trials(deepcopy=False)
    stale = [bool(t.user_attrs.get("stale")) for t in trials]
    failed = sum(t.state.name == "FAIL" and not s for t, s in zip(trials, stale, strict=True))
    return {"n_failed_trials": failed, "n_stale_trials": sum(stale)}


def sampler_doc(settings: TuneSettings, batch: int) -> dict[str, Any]:
    """The sampler of a study as ``study.json`` records it."""
    common = {"seed_per_slot": "SeedSequence([seed, slot])", "batch": batch,
              "slot_0": "default config" if settings.warm_start else "drawn"}
    if settings.sampler == "cmaes":
        return {"name": "CmaEsSampler", "x0": "default config",
                "sigma0": "optuna default (narrowest range / 6)", "categorical": "univariate TPESampler",
                "n_startup_trials": settings.n_startup, **common}
    return {"name": "TPESampler", "multivariate": True, "constant_liar": True,
            "n_startup_trials": settings.n_startup, **common}


def study_trials(out: str | Path, controller: str, setting: str) -> dict[int, tuple[dict[str, Any], float]]:
    """``{slot: (params, value)}`` of the complete trials of the study in ``out`` (for checks)."""
    import optuna

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    study = optuna.load_study(study_name=f"{controller}-{setting}",
                              storage=journal_storage(Path(out) / f"{controller}.journal"))
    return {int(t.user_attrs["slot"]): (dict(t.params), float(t.value))
            for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"}
