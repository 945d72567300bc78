"""Paired comparisons of controllers on the same episodes, and loading saved results.

Every controller of an :func:`ehagym.evaluation.runner.evaluate` run sees the same plant, load and
reference for a given seed, so the fair comparison of two controllers is **paired**: the per-seed
difference of a metric, with a bootstrap CI of its mean. :func:`paired_table` computes it from a
result in memory or from a saved ``summary.json`` (:func:`load_result`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ehagym.evaluation.metrics import METRICS
from ehagym.evaluation.runner import FORMAT_VERSION, EpisodeResult, EvaluationResult
from ehagym.evaluation.stats import bootstrap_ci, summarize_controller

__all__ = ["PAIRED_METRICS", "load_result", "paired_table", "result_from_dict"]

#: Metrics of a paired table: tracking, constraints, chatter.
PAIRED_METRICS = ("rmse", "e_max", "z1_violation_fraction", "x3bar_violation_fraction", "u_total_variation")


def result_from_dict(d: Mapping[str, Any], *, bootstrap_seed: int = 0) -> EvaluationResult:
    """Rebuild an :class:`EvaluationResult` from its ``to_dict()`` form (a ``summary.json``).

    The summaries are recomputed from the episodes (the same numbers for the same bootstrap seed).

    Raises
    ------
    ValueError
        If the file was written by another layout version (the supported one is named).
    """
    version = d.get("format_version")
    if version not in range(1, FORMAT_VERSION + 1):
        raise ValueError(f"result format_version {version!r} is not supported; this ehagym reads "
                         f"format_version 1 to {FORMAT_VERSION}")
    episodes = [EpisodeResult.from_dict(e) for e in d["episodes"]]
    n_act = int(d["n_actuators"])
    controllers = list(d["controllers"])
    return EvaluationResult(
        env_id=d["env_id"], env_kwargs=dict(d["env_kwargs"]), seeds=[int(s) for s in d["seeds"]],
        controllers=controllers, n_actuators=n_act, transient=float(d["window"]["transient_s"]),
        t_end=d["window"]["t_end_s"], episodes=episodes,
        summaries={c: summarize_controller(c, [e for e in episodes if e.controller == c], n_act,
                                           seed=bootstrap_seed) for c in controllers},
        n_computed=int(d.get("n_computed", 0)), n_reused=int(d.get("n_reused", 0)),
        controller_configs=dict(d.get("controller_configs") or {}),
    )


def load_result(path: str | os.PathLike[str]) -> EvaluationResult:
    """Load a saved ``summary.json`` (or the folder holding it) as an :class:`EvaluationResult`."""
    p = Path(path)
    if p.is_dir():
        p = p / "summary.json"
    return result_from_dict(json.loads(p.read_text(encoding="utf-8")))


def paired_table(
    result: Any, pairs: Sequence[tuple[str, str]], metrics: Sequence[str] = PAIRED_METRICS, seed: int = 0
) -> list[dict[str, Any]]:
    """Per-seed paired differences ``candidate - reference`` of an :class:`EvaluationResult`.

    Only seeds where both controllers finished (``ok``) on a feasible episode are paired; the row
    counts the others.

    Parameters
    ----------
    result : EvaluationResult
        Output of :func:`ehagym.evaluation.runner.evaluate` holding both controllers.
    pairs : sequence of (str, str)
        ``(candidate, reference)`` labels.
    metrics : sequence of str
        Metric names of :data:`ehagym.evaluation.metrics.METRICS`.
    seed : int
        Bootstrap seed.

    Returns
    -------
    list of dict
        One row per (pair, actuator, metric): ``candidate``, ``reference``, ``actuator``,
        ``metric``, ``n``, ``reference_mean``, ``candidate_mean``, ``diff_mean``, ``ci_low``,
        ``ci_high``, ``diff_median``, ``n_lower`` (seeds where the candidate's value is lower),
        ``rel_change`` (``diff_mean / reference_mean``), ``significant`` (CI excludes 0),
        ``n_failed_candidate``, ``n_failed_reference`` (SI units).
    """
    rows: list[dict[str, Any]] = []
    for cand, ref in pairs:
        for name in (cand, ref):
            if name not in result.controllers:
                raise ValueError(f"controller {name!r} not in the result; have {result.controllers}")
        ok = {}
        for lab in (cand, ref):
            ok[lab] = {e.seed: e for e in result.episodes if e.controller == lab}
        seeds = [s for s in result.seeds
                 if ok[cand][s].status == "ok" and ok[ref][s].status == "ok" and ok[ref][s].feasible]
        n_fail_c = sum(ok[cand][s].status != "ok" for s in result.seeds)
        n_fail_r = sum(ok[ref][s].status != "ok" for s in result.seeds)
        for i in range(result.n_actuators):
            for m in metrics:
                if m not in METRICS:
                    raise ValueError(f"unknown metric {m!r}; valid metrics are {list(METRICS)}")
                c = np.array([getattr(ok[cand][s].actuators[i], m) for s in seeds], dtype=float)
                r = np.array([getattr(ok[ref][s].actuators[i], m) for s in seeds], dtype=float)
                d = c - r
                lo, hi = bootstrap_ci(d, seed=seed) if d.size else (math.nan, math.nan)
                rm = float(r.mean()) if r.size else math.nan
                dm = float(d.mean()) if d.size else math.nan
                rows.append({
                    "candidate": cand, "reference": ref, "actuator": i, "metric": m, "n": int(d.size),
                    "reference_mean": rm, "candidate_mean": float(c.mean()) if c.size else math.nan,
                    "diff_mean": dm, "ci_low": lo, "ci_high": hi,
                    "diff_median": float(np.median(d)) if d.size else math.nan,
                    "n_lower": int((d < 0).sum()),
                    "rel_change": dm / rm if rm not in (0.0,) and math.isfinite(rm) else math.nan,
                    "significant": bool(d.size > 1 and (lo > 0.0 or hi < 0.0)),
                    "n_failed_candidate": int(n_fail_c), "n_failed_reference": int(n_fail_r),
                })
    return rows
