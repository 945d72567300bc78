"""Figures of the evaluation: box plots of the randomized benchmark, time series of the reproduction.

matplotlib is used with the non-interactive ``Agg`` backend (files only, no display needed).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ehagym.evaluation.metrics import METRICS, actuator_names, check_metric_names

if TYPE_CHECKING:  # pragma: no cover
    from ehagym.evaluation.runner import EvaluationResult

__all__ = ["BOX_METRICS", "boxplots", "time_series"]

#: Metrics shown by default in :func:`boxplots`.
BOX_METRICS = (
    "e_max", "sigma_e", "rmse", "x3bar_max", "x3bar_min", "z1_violation_fraction", "u_total_variation",
)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def boxplots(
    result: EvaluationResult,
    path: str | os.PathLike[str],
    metrics: Sequence[str] = BOX_METRICS,
    column_titles: Sequence[str] | None = None,
) -> Path:
    """Box plots of per-episode metrics, one box per controller, over feasible successful episodes.

    Parameters
    ----------
    result : EvaluationResult
        Output of :func:`ehagym.evaluation.evaluate`.
    path : path
        PNG file to write.
    metrics : sequence of str
        Per-actuator metrics (rows of the figure).
    column_titles : sequence of str, optional
        Column titles (default :func:`~ehagym.evaluation.metrics.actuator_names`).

    Returns
    -------
    Path
        The file written.
    """
    metrics = [m for m in check_metric_names(list(metrics)) if m in METRICS]
    plt = _plt()
    n_act = result.n_actuators
    names = list(column_titles or actuator_names(n_act))
    fig, axes = plt.subplots(len(metrics), n_act, figsize=(4.0 + 2.2 * n_act, 2.2 * len(metrics)),
                             squeeze=False)
    for r, m in enumerate(metrics):
        spec = METRICS[m]
        for i in range(n_act):
            ax = axes[r][i]
            data = []
            for label in result.controllers:
                vals = [e.actuators[i].as_dict()[m] * spec.display_scale for e in result.episodes
                        if e.controller == label and e.status == "ok" and e.feasible]
                data.append([v for v in vals if np.isfinite(v)] or [np.nan])
            ax.boxplot(data, showfliers=True)
            flat = np.array([v for d in data for v in d if np.isfinite(v)])
            # spread over orders of magnitude (a diverging controller beside good ones): log axis
            if flat.size and flat.min() > 0 and flat.max() / flat.min() > 50:
                ax.set_yscale("log")
                ax.minorticks_off()  # the decades are labelled; minor ticks cost a quarter of the drawing
            # n per box: failed (e.g. terminated) episodes are not in the boxes, so say how many are
            labels = [f"{c}\n(n={int(np.isfinite(d).sum())})"
                      for c, d in zip(result.controllers, data, strict=True)]
            ax.set_xticks(range(1, len(result.controllers) + 1), labels, rotation=30, fontsize=7)
            ax.set_ylabel(f"{m} [{spec.display_unit}]", fontsize=7)
            ax.tick_params(axis="y", labelsize=7)
            ax.grid(True, alpha=0.3)
            if r == 0:
                ax.set_title(names[i], fontsize=9)
    n = len(result.seeds)
    fig.suptitle(f"{result.env_id}: {n} seeds, t >= {result.transient} s (successful feasible episodes; "
                 "n per box)", fontsize=9, y=1.0 - 0.1 / fig.get_figheight(), va="top")
    # a fixed layout for this grid (tight_layout measures every label and costs seconds)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.06, top=1.0 - 0.7 / fig.get_figheight(),
                        wspace=0.3, hspace=0.8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def time_series(
    series: Mapping[str, tuple[np.ndarray, np.ndarray]],
    path: str | os.PathLike[str],
    *,
    ylabel: str,
    title: str,
    panel_names: Sequence[str],
    scale: float = 1.0,
    bands: Sequence[tuple[float, float] | None] | None = None,
) -> Path:
    """One panel per column: time series of several signals (controllers or estimates).

    Parameters
    ----------
    series : mapping of str to (t, values)
        ``t`` of shape ``(n,)`` and ``values`` of shape ``(n, n_panels)``; one line per entry.
    path : path
        PNG file to write.
    ylabel, title : str
        Axis label and figure title.
    panel_names : sequence of str
        Title of each panel (column of ``values``).
    scale : float
        Factor applied to the values (unit conversion).
    bands : sequence of (float, float) or None, optional
        Per panel, horizontal dashed lines (bounds) in the scaled unit.

    Returns
    -------
    Path
        The file written.
    """
    plt = _plt()
    n_p = len(panel_names)
    fig, axes = plt.subplots(n_p, 1, figsize=(8, 2.4 * n_p), squeeze=False, sharex=True)
    for p in range(n_p):
        ax = axes[p][0]
        for label, (t, vals) in series.items():
            v = np.asarray(vals, dtype=float)
            v = v.reshape(v.shape[0], -1)
            if p < v.shape[1]:
                ax.plot(np.asarray(t)[: v.shape[0]], v[:, p] * scale, lw=0.8, label=label)
        if bands is not None and p < len(bands) and bands[p] is not None:
            for b in bands[p]:
                ax.axhline(b, color="k", ls="--", lw=0.7)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.set_title(panel_names[p], fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1][0].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
