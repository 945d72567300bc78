"""What each bench effect does to each law: one effect off at a time, paired against the full preset.

Each law runs its ``bench_real`` protocol winner on the same :data:`N_PLANTS` feasible
``paper_bounds`` plants (seeds from ``EVALUATION_SEEDS["bench_real_effects"]``, episodes of
:data:`EPISODE_LENGTH` s, bench sensors) twice: in the ``bench_real`` preset, and in the preset with
one :data:`GROUPS` effect turned off. The per-plant difference of the RMS tracking error (mean over
both actuators; the preset without the effect minus the preset) gives the effect's share: its mean
with a seeded bootstrap CI, absolute [mm] and relative to the preset's mean RMS. A plant lost in
either run is counted per variant (when and why) and left out of the pair.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ehagym.evaluation import executors
from ehagym.evaluation.episode import make_batches, run_batch
from ehagym.evaluation.results import atomic_write_text
from ehagym.evaluation.runner import ControllerEntry, EpisodeResult, EpisodeTask
from ehagym.evaluation.seeds import EVALUATION_SEEDS
from ehagym.evaluation.stats import bootstrap_ci
from ehagym.evaluation.tuning.plants import ENV_ID, Plant, feasible_random
from ehagym.scenario.effects import EffectsConfig, effects_config

__all__ = ["GROUPS", "effects_table", "markdown", "run"]

#: Each effect and the fields that turn it off (set to 0); fields the config lacks are skipped.
GROUPS: dict[str, tuple[str, ...]] = {
    "seal friction": ("coulomb_force", "static_force"),
    "second-order spool": ("spool_frequency",),
    "finite supply": ("pump_flow",),
    "dead band": ("dead_band",),
    "hysteresis": ("hysteresis",),
    "actuation delay": ("actuation_delay",),
    "measurement delay": ("measurement_delay",),
}
N_PLANTS = 24
EPISODE_LENGTH = 3.0
TRANSIENT = 0.5
SEEDS = EVALUATION_SEEDS["bench_real_effects"]


def _without(fx: EffectsConfig, fields: Sequence[str]) -> EffectsConfig | None:
    """``fx`` with ``fields`` set to 0, or ``None`` if the effect is already off (or not modelled)."""
    have = {f.name for f in dataclasses.fields(EffectsConfig)}
    on = [f for f in fields if f in have and getattr(fx, f) != 0]
    return dataclasses.replace(fx, **{f: 0 for f in fields if f in have}) if on else None


def _lost(results: Any) -> list[dict[str, Any]]:
    """The lost episodes: seed and reason (when, which actuator, what ended it)."""
    return [{"seed": r.seed, "reason": r.reason, "failure": r.failure.as_dict() if r.failure else None}
            for r in results if r.status != "ok"]


def _rms(r: EpisodeResult) -> float | None:
    return float(np.mean([a.rmse for a in r.actuators])) if r.status == "ok" and r.actuators else None


def effects_table(preset: EffectsConfig, configs: Mapping[str, Mapping[str, Any]], plants: Sequence[Plant],
                  workers: int) -> dict[str, Any]:
    """The table's data: per law and effect the paired RMS difference (see the module docstring)."""
    variants: dict[str, EffectsConfig] = {"preset": preset}
    for name, fields in GROUPS.items():
        v = _without(preset, fields)
        if v is not None:
            variants[name] = v
    tasks = [
        EpisodeTask(ENV_ID, {**p.env_kwargs, "sensors": "bench", "effects": fx.to_dict(),
                             "episode_length": EPISODE_LENGTH},
                    ControllerEntry(f"{law}|{vname}", "spec", law, dict(cfg)), p.seed, TRANSIENT, None)
        for vname, fx in variants.items() for law, cfg in configs.items() for p in plants
    ]
    with executors.open_executor(workers) as ex:
        got = {(o.result.controller, o.result.seed): o.result
               for batch in ex.map(run_batch, make_batches(tasks, ex.parallel)) for o in batch}
    out: dict[str, Any] = {}
    for law in configs:
        base = {p.seed: got[(f"{law}|preset", p.seed)] for p in plants}
        base_rms = [_rms(r) for r in base.values()]
        ok = [v for v in base_rms if v is not None]
        entry: dict[str, Any] = {
            "preset_rms_mm": 1e3 * float(np.mean(ok)) if ok else None,
            "preset_failed": _lost(base.values()),
            "effects": {},
        }
        for vname in variants:
            if vname == "preset":
                continue
            runs = {p.seed: got[(f"{law}|{vname}", p.seed)] for p in plants}
            pairs = [(_rms(runs[s]), _rms(base[s])) for s in runs]
            diff = np.array([1e3 * (a - b) for a, b in pairs if a is not None and b is not None])
            lo, hi = bootstrap_ci(diff, seed=0) if diff.size else (None, None)
            mean = float(diff.mean()) if diff.size else None
            ref = entry["preset_rms_mm"]
            entry["effects"][vname] = {
                "off_minus_preset_rms_mm": mean, "ci95_mm": [lo, hi], "n_pairs": int(diff.size),
                "relative": (mean / ref) if mean is not None and ref else None,
                "failed_without": _lost(runs.values()),
            }
        out[law] = entry
    return {"plants": [p.seed for p in plants], "episode_length": EPISODE_LENGTH, "transient": TRANSIENT,
            "sensors": "bench", "preset": preset.to_dict(),
            "variants": {k: v.to_dict() for k, v in variants.items()}, "laws": out}


def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def markdown(doc: Mapping[str, Any]) -> str:
    """The table: per effect and law, what turning the effect off changes in RMS (mm, % and CI)."""
    laws = list(doc["laws"])
    effects = list(dict.fromkeys(e for law in laws for e in doc["laws"][law]["effects"]))
    head = "| effect turned off | " + " | ".join(f"`{law}`" for law in laws) + " |"
    lines = [head, "|" + "---|" * (len(laws) + 1)]
    def _preset(law: str) -> str:
        d = doc["laws"][law]
        rms = "no episode finished" if d["preset_rms_mm"] is None else f"{d['preset_rms_mm']:.3f} mm"
        return f"{rms}; {len(d['preset_failed'])} of {len(doc['plants'])} lost"

    lines.append("| (the preset's RMS; episodes lost) | " + " | ".join(_preset(law) for law in laws) + " |")
    for e in effects:
        cells = []
        for law in laws:
            d = doc["laws"][law]["effects"].get(e)
            if d is None:
                cells.append("-")
                continue
            if d["off_minus_preset_rms_mm"] is None:
                n_pre = len(doc["laws"][law]["preset_failed"])
                cells.append(f"no pair: {n_pre} lost with the preset, {len(d['failed_without'])} without")
                continue
            ci = d["ci95_mm"]
            cells.append(f"{d['off_minus_preset_rms_mm']:+.3f} mm ({100 * d['relative']:+.1f} %), "
                         f"CI [{ci[0]:+.3f}, {ci[1]:+.3f}]" + (f", {len(d['failed_without'])} lost"
                                                              if d["failed_without"] else ""))
        lines.append(f"| {e} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(doc: Mapping[str, Any], path: Path) -> None:
    """A bar chart of the relative RMS change per effect and law (with the CI as error bars)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    laws = list(doc["laws"])
    effects = list(dict.fromkeys(e for law in laws for e in doc["laws"][law]["effects"]))
    fig, ax = plt.subplots(figsize=(8, 3.6))
    w = 0.8 / max(len(laws), 1)
    for i, law in enumerate(laws):
        d = doc["laws"][law]
        ref = d["preset_rms_mm"] or float("nan")
        vals = [100 * (d["effects"].get(e, {}).get("relative") or np.nan) for e in effects]
        cis = [d["effects"].get(e, {}).get("ci95_mm") or [np.nan, np.nan] for e in effects]
        err = np.array([[100 * (v / 100 * ref - (c[0] if c[0] is not None else np.nan)) / ref,
                         100 * ((c[1] if c[1] is not None else np.nan) - v / 100 * ref) / ref]
                        for v, c in zip(vals, cis, strict=True)]).T
        err = np.where(err < 0.0, 0.0, err)  # a CI of one pair is the value itself (rounding aside)
        ax.bar(np.arange(len(effects)) + i * w, vals, w, yerr=err, label=law, capsize=2)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xticks(np.arange(len(effects)) + 0.4 - w / 2)
    ax.set_xticklabels(effects, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("RMS change with the effect off [%]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(preset_name: str, configs: Mapping[str, Mapping[str, Any]], out: Path, workers: int,
        figure_path: Path | None = None) -> dict[str, Any]:
    """Compute the table for the shipped preset ``preset_name`` and write ``out`` (JSON) and the figure."""
    plants = feasible_random(SEEDS.start, N_PLANTS, EPISODE_LENGTH)
    if plants[-1].seed >= SEEDS.stop:
        raise RuntimeError(f"the {N_PLANTS} feasible plants need seeds beyond {SEEDS}")
    doc = effects_table(effects_config(preset_name), configs, plants, workers)
    doc["preset_name"] = preset_name
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    if figure_path is not None:
        figure(doc, figure_path)
    return doc
