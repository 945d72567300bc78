"""The ``bench_real`` preset's unknowns fitted on the PI row of Table II, and the rows it predicts.

The paper's PI runs with its printed gains and is model-free, so its Table II row follows the
plant's own gains: the cleanest calibration target the paper offers. :func:`fit` runs the paper's
PI on the nominal arm (Table II's scenario, :data:`ehagym.evaluation.reproduce.BASE_ENV_KWARGS`)
with the bench sensors and the bench effects (:class:`ehagym.scenario.effects.EffectsConfig`),
averaged over :data:`FIT_SEEDS` (sensor-noise draws: the encoder's phase and the pressure noise),
and searches the :data:`FREE` parameters within their physical ranges for the smallest residual

    r = sqrt(mean_i log(sim_i / paper_i)^2)

over the :data:`TARGETS` of both actuators (six numbers for at most :data:`FREE`'s four unknowns;
``mu_e``, a few hundredths of a millimetre in the paper, is reported, not fitted). The other
effects stay at their datasheet nominal values (:data:`ehagym.scenario.effects.RANGES`). The fit's
uncertainty is the set of evaluated parameter values whose residual is within the noise of the
best one (its per-seed residuals' standard error, twice), with each parameter's span over it.

:func:`predict` then runs controllers in the fitted preset on :data:`REPORT_SEEDS` (seeds the fit
never saw) and writes their Table II rows beside the paper's, with the ratio sim / paper per index
and the mean ``|log ratio|``. Both write ``calibration.json`` (:func:`save`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ehagym.evaluation import executors
from ehagym.evaluation.episode import make_batches, run_batch
from ehagym.evaluation.reproduce import BASE_ENV_KWARGS, PAPER_TABLE2, TRANSIENT
from ehagym.evaluation.results import atomic_write_text
from ehagym.evaluation.runner import ControllerEntry, EpisodeResult, EpisodeTask
from ehagym.evaluation.seeds import CALIBRATION_SEEDS, EVALUATION_SEEDS, check_unregistered
from ehagym.evaluation.stats import summarize_values
from ehagym.scenario.effects import RANGES, EffectsConfig

__all__ = ["FIT_SEEDS", "FREE", "REPORT_SEEDS", "TARGETS", "fit", "predict", "rows", "save"]

ENV_ID = "ehagym/HydraulicArm-v0"
ARMS = ("upper", "fore")
#: Indices of a row (``calibration.json``), each ``[upper, fore]``, in mm / bar.
INDICES: dict[str, tuple[str, float]] = {
    "e_max_mm": ("e_max", 1e3), "sigma_e_mm": ("sigma_e", 1e3), "mu_e_mm": ("mu_e", 1e3),
    "x3bar_max_bar": ("x3bar_max", 1e-5),
}
#: Indices the fit matches (both actuators each).
TARGETS = ("e_max_mm", "sigma_e_mm", "x3bar_max_bar")
#: The unknowns the fit searches, each within its physical range, log-uniform: the valve's
#: bandwidth and dead band, the seals' Coulomb friction and the pump's flow. Four for six targets.
FREE: dict[str, tuple[float, float]] = {
    "spool_frequency": RANGES["spool_frequency"][1],
    "dead_band": (1e-3, RANGES["dead_band"][1][1]),
    "coulomb_force": RANGES["coulomb_force"][1],
    "pump_flow": RANGES["pump_flow"][1],
}
#: Relief valve's pressure override at the full pump flow [Pa]: 10 % of the 40-bar setting, the
#: datasheet class of a direct relief valve over its flow range.
RELIEF_OVERRIDE = 4e5
#: Fields tied to a free one: the breakaway friction to the Coulomb one by their nominal ratio;
#: the relief valve's gain to the pump flow, so that passing the whole pump flow overrides the
#: setting by :data:`RELIEF_OVERRIDE` whatever the pump (a fixed gain would let a large pump hold
#: the supply far above ``p_s``).
TIED: dict[str, tuple[str, float]] = {
    "static_force": ("coulomb_force", RANGES["static_force"][0] / RANGES["coulomb_force"][0]),
    "relief_gain": ("pump_flow", 1.0 / RELIEF_OVERRIDE),
}
#: Sensor seeds of the fit (the nominal plant: a seed draws only the sensors' noise).
FIT_SEEDS = CALIBRATION_SEEDS
#: Sensor seeds of the reported rows (none of the fit's).
REPORT_SEEDS = EVALUATION_SEEDS["bench_real_rows"]
#: The paper's column of each controller.
COLUMN = {"pi": "PI", "qlf_dob": "QLFDOB", "blf_dsc": "Proposed"}
SENSORS = "bench"


def paper_row(column: str) -> dict[str, list[float]]:
    """The paper's Table II row of ``column`` in :data:`INDICES`'s shape."""
    return {k: [PAPER_TABLE2[column][a][k] for a in ARMS] for k in INDICES}


def _tasks(label: str, controller: str, cfg: Mapping[str, Any] | None, effects: EffectsConfig,
           seeds: Sequence[int]) -> list[EpisodeTask]:
    kw = {**BASE_ENV_KWARGS, "sensors": SENSORS, "effects": effects.to_dict()}
    return [EpisodeTask(ENV_ID, kw, ControllerEntry(label, "spec", controller, dict(cfg or {})), int(s),
                        TRANSIENT, None) for s in seeds]


def _row(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """The seed-mean Table II row of ``results`` (``None`` entries and the failures if any failed)."""
    failed = [{"seed": r.seed, "reason": r.reason} for r in results if r.status != "ok"]
    if failed:
        return {**{k: [None, None] for k in INDICES}, "failed": failed}
    out: dict[str, Any] = {}
    for k, (name, scale) in INDICES.items():
        per = np.array([[r.actuators[i].as_dict()[name] * scale for i in range(2)] for r in results])
        out[k] = [float(v) for v in per.mean(axis=0)]
        out[k.replace("_mm", "_sd_mm").replace("_bar", "_sd_bar")] = [float(v) for v in per.std(axis=0)]
    return out


def residual(row: Mapping[str, Any], column: str = "PI") -> float:
    """RMS log ratio sim / paper over the :data:`TARGETS` of both actuators (``inf`` if failed)."""
    paper = paper_row(column)
    logs = [math.log(row[k][i] / paper[k][i]) for k in TARGETS for i in range(2)
            if row[k][i] is not None and row[k][i] > 0]
    if len(logs) < 2 * len(TARGETS):
        return math.inf
    return math.sqrt(sum(v * v for v in logs) / len(logs))


def rows(jobs: Mapping[str, tuple[str, Mapping[str, Any] | None, EffectsConfig]], seeds: Sequence[int],
         executor: executors.Executor, per_seed: bool = False) -> dict[str, Any]:
    """``{label: row}`` of each ``label: (controller, config, effects)``, all episodes in one map.

    With ``per_seed`` also ``{label: [row of each seed]}`` (the fit's noise).
    """
    tasks = [t for label, (c, cfg, fx) in jobs.items() for t in _tasks(label, c, cfg, fx, seeds)]
    got = {(o.result.controller, o.result.seed): o.result
           for batch in executor.map(run_batch, make_batches(tasks, executor.parallel)) for o in batch}
    out = {label: _row([got[(label, int(s))] for s in seeds]) for label in jobs}
    if per_seed:
        return {label: (out[label], [_row([got[(label, int(s))]]) for s in seeds]) for label in jobs}
    return out


def _effects(base: EffectsConfig, values: Mapping[str, float]) -> EffectsConfig:
    tied = {k: values[src] * ratio for k, (src, ratio) in TIED.items() if src in values}
    return dataclasses.replace(base, **values, **tied)


def nominal_effects() -> EffectsConfig:
    """Every effect at its datasheet nominal value (the fit's starting point and fixed values)."""
    fields = {f.name for f in dataclasses.fields(EffectsConfig)}
    return EffectsConfig(**{k: v[0] for k, v in RANGES.items() if k in fields})


def fit(n_trials: int, workers: int, seed: int = 0, batch: int = 4,
        free: Mapping[str, tuple[float, float]] | None = None,
        seeds: Sequence[int] = FIT_SEEDS) -> dict[str, Any]:
    """Fit the :data:`FREE` parameters on the PI row (Optuna TPE, ``batch`` candidates per round).

    Returns the ``calibration.json`` fit section: the parameters, the residual and its noise, the
    uncertainty set and every trial.
    """
    import optuna

    free = dict(FREE if free is None else free)
    check_unregistered(**{"calibration seeds": seeds})
    base = nominal_effects()
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(12, n_trials))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    trials: list[dict[str, Any]] = []
    with executors.open_executor(workers) as ex:
        while len(trials) < n_trials:
            asked = [study.ask() for _ in range(min(batch, n_trials - len(trials)))]
            cands = {f"t{t.number}": {k: t.suggest_float(k, lo, hi, log=lo > 0)
                                      for k, (lo, hi) in free.items()} for t in asked}
            got = rows({lab: ("pi", None, _effects(base, v)) for lab, v in cands.items()}, seeds, ex,
                       per_seed=True)
            for t in asked:
                lab = f"t{t.number}"
                row, per = got[lab]
                r = residual(row)
                per_r = [residual(p) for p in per]
                study.tell(t, r if math.isfinite(r) else 1e3)
                trials.append({"number": t.number, "parameters": cands[lab], "residual": r,
                               "seed_residuals": per_r, "row": row})
            best_r = min(d["residual"] for d in trials)
            print(f"calibration: {len(trials)}/{n_trials} trials, best residual {best_r:.4f}", flush=True)
    for d in trials:  # JSON has no infinity: a failed candidate's residual is null
        d["residual"] = None if not math.isfinite(d["residual"]) else d["residual"]
        d["seed_residuals"] = [v if math.isfinite(v) else None for v in d["seed_residuals"]]
    ok = [d for d in trials if d["residual"] is not None]
    if not ok:
        raise RuntimeError("calibration: every candidate failed an episode")
    best = min(ok, key=lambda d: d["residual"])
    finite = [v for v in best["seed_residuals"] if v is not None]
    noise = 2.0 * summarize_values(finite, "max").std / math.sqrt(len(finite)) if len(finite) > 1 else 0.0
    within = [d for d in ok if d["residual"] <= best["residual"] + noise]
    span = {k: [min(d["parameters"][k] for d in within), max(d["parameters"][k] for d in within)]
            for k in free}
    return {
        "free": {k: list(v) for k, v in free.items()},
        "fixed": {k: v for k, v in base.to_dict().items() if k not in free and k not in TIED},
        "fit_seeds": [int(x) for x in seeds],
        "targets": list(TARGETS),
        "residual_formula": "sqrt(mean over targets and actuators of log(sim / paper)^2)",
        "parameters": _effects(base, best["parameters"]).to_dict(),
        "tied": {k: {"to": src, "ratio": ratio} for k, (src, ratio) in TIED.items()},
        "residual": best["residual"],
        "noise": noise,
        "noise_rule": "twice the standard error of the best parameters' per-seed residuals",
        "uncertainty": {"n_within": len(within), "n_trials": len(trials), "span": span},
        "fit_row": best["row"],
        "trials": trials,
    }


def ratios(row: Mapping[str, Any], column: str) -> dict[str, Any]:
    """Per index the ratio sim / paper ``[upper, fore]`` and the mean ``|log ratio|`` over them."""
    paper = paper_row(column)
    out: dict[str, Any] = {}
    logs = []
    for k in INDICES:
        rs = []
        for i in range(2):
            s, p = row[k][i], paper[k][i]
            rs.append(None if s is None or p == 0 else float(s / p))
            if rs[-1] is not None and rs[-1] > 0 and k != "mu_e_mm":
                logs.append(abs(math.log(rs[-1])))
        out[k] = rs
    out["mean_abs_log_ratio"] = float(np.mean(logs)) if logs else None
    out["mean_abs_log_ratio_over"] = [k for k in INDICES if k != "mu_e_mm"]
    return out


def predict(effects: EffectsConfig, configs: Mapping[str, tuple[str, Mapping[str, Any] | None, str]],
            workers: int) -> dict[str, Any]:
    """Rows of ``{label: (controller, config, source)}`` in ``effects`` on :data:`REPORT_SEEDS`."""
    with executors.open_executor(workers) as ex:
        got = rows({lab: (c, cfg, effects) for lab, (c, cfg, _) in configs.items()}, REPORT_SEEDS, ex)
    out = {}
    for lab, (c, _, source) in configs.items():
        row = got[lab]
        entry = {**row, "controller": c, "config": source}
        if "failed" not in row:
            entry["vs_paper"] = ratios(row, COLUMN[c])
        out[lab] = entry
    return out


def save(doc: Mapping[str, Any], path: Path) -> None:
    """Write ``calibration.json`` (atomically: a failed run leaves the old file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")


# ---- command line -------------------------------------------------------------------------------

#: Where ``ehagym calibrate`` writes by default.
DEFAULT_OUT = Path("docs/results/bench_real/calibration.json")
#: Where the fitted preset ships (loaded by :data:`ehagym.scenario.effects.PRESETS`).
PRESET_FILE = Path("configs/effects/bench_real.yaml")


def _winner_configs(setting: str, controllers: Sequence[str]) -> dict[str, tuple[str, Any, str]]:
    """The protocol's winners of ``setting`` (``benchmarks/results/protocol/<setting>/<c>/winner.yaml``)."""
    import yaml

    out: dict[str, tuple[str, Any, str]] = {"pi": ("pi", None, "controllers/pi.yaml (the paper's gains)")}
    for c in controllers:
        path = Path("benchmarks/results/protocol") / setting / c / "winner.yaml"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: run `ehagym protocol --setting {setting}` first")
        out[c] = (c, dict(yaml.safe_load(path.read_text(encoding="utf-8")) or {}), str(path))
    return out


def write_preset(parameters: Mapping[str, Any], path: Path = PRESET_FILE) -> None:
    """Write the fitted effects as the shipped preset file (atomically)."""
    import yaml

    text = ("# The bench_real preset's effects: fitted on the PI row of Table II by `ehagym calibrate`\n"
            "# (docs/results/bench_real/calibration.json); sensors: bench.\n"
            + yaml.safe_dump(dict(parameters), sort_keys=False))
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)


def add_arguments(p: Any) -> None:
    """Arguments of ``ehagym calibrate``."""
    p.add_argument("--stage", choices=("fit", "predict", "effects", "all"), default="all",
                   help="fit the preset on PI's row, predict the tuned laws' rows, tabulate what each "
                        "effect does to each law, or all three")
    p.add_argument("--trials", type=int, default=64, help="fit candidates (default 64)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per CPU)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--preset", type=Path, default=PRESET_FILE, help="where the fitted preset is written")
    p.add_argument("--controllers", default="qlf_dob,blf_dsc",
                   help="laws whose bench_real protocol winners are predicted")
    p.add_argument("--effects-out", type=Path, default=DEFAULT_OUT.parent / "effects.json")
    p.add_argument("--effects-figure", type=Path, default=Path("docs/img/bench_real_effects.png"))


def run(args: Any) -> int:
    """Run ``ehagym calibrate``."""
    import os

    from ehagym.scenario.effects import effects_config

    workers = args.workers or os.cpu_count() or 1
    doc: dict[str, Any] = json.loads(args.out.read_text(encoding="utf-8")) if args.out.is_file() else {}
    if args.stage in ("fit", "all"):
        section = fit(args.trials, workers)
        doc = {"calibrated_on": "pi", "sensors": SENSORS, "parameters": section["parameters"],
               "fit": section, "paper": {c: paper_row(col) for c, col in COLUMN.items()}, "rows": {}}
        save(doc, args.out)
        write_preset(section["parameters"], args.preset)
    if args.stage in ("predict", "all"):
        if "parameters" not in doc:
            raise SystemExit(f"{args.out}: no fit; run `ehagym calibrate --stage fit` first")
        fx = effects_config(doc["parameters"])
        ctrls = [c for c in args.controllers.split(",") if c]
        doc["rows"] = predict(fx, _winner_configs("bench_real", ctrls), workers)
        doc["rows_seeds"] = list(REPORT_SEEDS)
        doc["rows_note"] = ("pi runs the paper's printed gains (the row the fit matched, here on seeds the "
                            "fit never saw); the other laws run the verdict protocol's bench_real winners "
                            "(the paper's own gains for them do not run as printed): predictions, not fits")
        save(doc, args.out)
    if args.stage in ("effects", "all"):
        from ehagym.evaluation import effects_table

        ctrls = ["pi", *(c for c in args.controllers.split(",") if c and c != "pi")]
        winners = _winner_configs("bench_real", ctrls)
        effects_table.run("bench_real", {c: winners[c][1] or {} for c in ctrls}, args.effects_out, workers,
                          args.effects_figure)
    return 0
