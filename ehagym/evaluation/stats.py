"""Statistics: a run's episodes aggregated, and paired bootstrap comparisons over plants.

Aggregation of a run
--------------------
:func:`summarize_controller` aggregates one controller's episodes: the successful feasible
episodes (the headline numbers) and the successful infeasible ones apart, each a
:class:`GroupSummary` (:func:`summarize_group`) of one :class:`MetricSummary` per metric and
actuator (:func:`summarize_values`: mean, sample std, median, the worst case in the direction of
:data:`ehagym.evaluation.metrics.METRICS` and a 95 % percentile-bootstrap interval of the mean,
:func:`bootstrap_ci`, from a seeded generator, so it is reproducible); failed episodes carry no
metrics and are listed with their reasons; :func:`headline` gives the robustness figures.

Paired comparisons
------------------
The unit of a comparison is the **plant**: every controller of a setting is evaluated on the same
final-test plants, so a comparison of two controllers is paired, and the bootstrap resamples
plants (with replacement) and recomputes the mean of the per-plant difference ``B - A``.

Resampling scheme
~~~~~~~~~~~~~~~~~
:func:`bootstrap_indices` draws the resampled plant indices **once per family** from one
``numpy.random.default_rng(seed)`` (PCG64): an integer array of shape ``(n_resamples, n_plants)``.
Every comparison of the family (each pair of controllers, metric and actuator) reuses the same
resamples, so the family is one joint bootstrap of the plant population and a comparison's
interval does not depend on which other comparisons were made or in which order.

A comparison may be defined on a subset of the plants only (a tracking index exists only where
both controllers finished): its per-plant differences carry NaN elsewhere, and
:func:`paired_bootstrap_means` averages, in each resample, the finite differences among the
resampled plants (a ratio estimator over the resampled plant population). A resample that holds
no finite difference gives NaN and is left out of the interval and of the p-value.

p-value and intervals
~~~~~~~~~~~~~~~~~~~~~
:func:`bootstrap_p_value` is the two-sided percentile-bootstrap p-value of "mean difference = 0":
``2 min(share of resampled means <= 0, share >= 0)``, floored at ``1 / (n_resamples + 1)`` (a finite
number of resamples cannot show a smaller one) and capped at 1. :func:`holm` applies Holm's
step-down to a family of such p-values and gives, besides the adjusted p-values, the per-test
level at which a comparison's interval is taken (:class:`HolmResult`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ehagym.evaluation.metrics import EPISODE_METRICS, METRICS, Worst

if TYPE_CHECKING:
    from ehagym.evaluation.episode import EpisodeResult
    from ehagym.evaluation.failures import FailureAnalysis

__all__ = [
    "ControllerSummary",
    "GroupSummary",
    "HolmResult",
    "MetricSummary",
    "bootstrap_ci",
    "bootstrap_indices",
    "bootstrap_p_value",
    "headline",
    "holm",
    "paired_bootstrap_means",
    "percentile_ci",
    "strict_json",
    "summarize_controller",
    "summarize_group",
    "summarize_values",
]


def bootstrap_indices(n_plants: int, n_resamples: int, seed: int) -> NDArray[np.int64]:
    """Resampled plant indices of one family, drawn once from a seeded generator.

    Parameters
    ----------
    n_plants : int
        Number of plants of the family (the final-test plants every controller ran).
    n_resamples : int
        Number of bootstrap resamples.
    seed : int
        Seed of :func:`numpy.random.default_rng`.

    Returns
    -------
    ndarray of int64, shape (n_resamples, n_plants)
        Row ``r`` lists the plants of resample ``r`` (drawn with replacement).

    Examples
    --------
    >>> idx = bootstrap_indices(5, 3, seed=0)
    >>> idx.shape, bool((bootstrap_indices(5, 3, seed=0) == idx).all())
    ((3, 5), True)
    """
    if n_plants < 1 or n_resamples < 1:
        raise ValueError(f"need at least one plant and one resample, got {n_plants} and {n_resamples}")
    rng = np.random.default_rng(seed)
    return rng.integers(0, n_plants, size=(n_resamples, n_plants), dtype=np.int64)


def paired_bootstrap_means(diff: NDArray[np.float64], idx: NDArray[np.int64]) -> NDArray[np.float64]:
    """Bootstrap distribution of the mean of per-plant differences, over their finite entries.

    Parameters
    ----------
    diff : ndarray, shape (n_plants,)
        Per-plant difference ``B - A``; NaN where the comparison is not defined on a plant.
    idx : ndarray of int, shape (n_resamples, n_plants)
        Resampled plant indices (:func:`bootstrap_indices`).

    Returns
    -------
    ndarray, shape (n_resamples,)
        Mean of the finite differences of each resample; NaN for a resample holding none.

    Examples
    --------
    >>> d = np.array([1.0, np.nan, 3.0])
    >>> paired_bootstrap_means(d, np.array([[0, 1, 2], [1, 1, 1], [2, 2, 0]])).tolist()
    [2.0, nan, 2.3333333333333335]
    """
    d = np.asarray(diff, dtype=float)
    if d.ndim != 1 or idx.ndim != 2 or idx.shape[1] != d.size:
        raise ValueError(f"diff must have shape (n,) and idx (n_resamples, n); got {d.shape} and {idx.shape}")
    ok = np.isfinite(d)
    total = np.where(ok, d, 0.0)[idx].sum(axis=1)
    count = ok[idx].sum(axis=1)
    out = np.full(idx.shape[0], np.nan)
    np.divide(total, count, out=out, where=count > 0)
    return out


def bootstrap_p_value(means: NDArray[np.float64]) -> float:
    """Two-sided percentile-bootstrap p-value of "the mean difference is zero".

    ``p = 2 min(share of means <= 0, share of means >= 0)`` over the finite resampled means,
    floored at ``1 / (n + 1)`` for ``n`` finite resamples and capped at 1; 1 when none is finite.

    Parameters
    ----------
    means : ndarray, shape (n_resamples,)
        Bootstrap distribution of the mean difference (:func:`paired_bootstrap_means`).

    Returns
    -------
    float
        The p-value in ``[1 / (n + 1), 1]``.

    Examples
    --------
    >>> bootstrap_p_value(np.array([0.5, 1.0, 2.0, -0.1]))
    0.5
    >>> bootstrap_p_value(np.array([0.5, 1.0, 2.0, 0.1]))
    0.2
    """
    m = np.asarray(means, dtype=float)
    m = m[np.isfinite(m)]
    if m.size == 0:
        return 1.0
    share_le = np.count_nonzero(m <= 0.0) / m.size
    share_ge = np.count_nonzero(m >= 0.0) / m.size
    return float(min(1.0, max(2.0 * min(share_le, share_ge), 1.0 / (m.size + 1))))


def percentile_ci(means: NDArray[np.float64], level: float) -> tuple[float, float]:
    """Percentile interval of a bootstrap distribution at a confidence level.

    Parameters
    ----------
    means : ndarray, shape (n_resamples,)
        Bootstrap distribution; non-finite entries are left out.
    level : float
        Confidence level in ``(0, 1)``; the interval spans the ``(1 - level) / 2`` and
        ``(1 + level) / 2`` quantiles (numpy's default linear interpolation).

    Returns
    -------
    (float, float)
        Lower and upper bounds; NaN when no resample is finite.
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    m = np.asarray(means, dtype=float)
    m = m[np.isfinite(m)]
    if m.size == 0:
        return (float("nan"), float("nan"))
    lo, hi = np.quantile(m, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return (float(lo), float(hi))


@dataclass(frozen=True, slots=True)
class HolmResult:
    """Holm's step-down over a family of ``m`` p-values.

    Attributes
    ----------
    p_adjusted : ndarray, shape (m,)
        Holm-adjusted p-values, in the input order:
        ``max over j <= rank of min(1, (m - j + 1) p_(j))`` with ``p_(1) <= ... <= p_(m)``.
    rejected : ndarray of bool, shape (m,)
        ``p_adjusted <= alpha``: the hypotheses the step-down rejects.
    alpha_test : ndarray, shape (m,)
        The level at which each comparison is judged, ``alpha / (m - k + 1)`` with ``k`` its rank
        in the ascending order of p-values, capped at the step where the procedure stopped (every
        comparison from the first one not rejected onward is judged at that step's level). A
        comparison's interval is the ``1 - alpha_test`` interval, so a rejected comparison's interval
        excludes zero and a retained one's includes it (up to ties at the boundary).
    alpha : float
        The family-wise error rate.
    """

    p_adjusted: NDArray[np.float64]
    rejected: NDArray[np.bool_]
    alpha_test: NDArray[np.float64]
    alpha: float


def holm(p_values: Sequence[float] | NDArray[np.float64], alpha: float = 0.05) -> HolmResult:
    """Holm-Bonferroni step-down correction of a family of p-values.

    Ties keep their input order (a stable sort), so the result is a function of the input alone.

    Parameters
    ----------
    p_values : sequence of float, length m
        Unadjusted p-values.
    alpha : float
        Family-wise error rate.

    Returns
    -------
    HolmResult
        Adjusted p-values, rejections and per-comparison levels, in the input order.

    Examples
    --------
    >>> r = holm([0.01, 0.04, 0.03], alpha=0.05)
    >>> r.p_adjusted.tolist(), r.rejected.tolist()
    ([0.03, 0.06, 0.06], [True, False, False])
    >>> [round(a, 6) for a in r.alpha_test.tolist()]
    [0.016667, 0.025, 0.025]
    """
    p = np.asarray(p_values, dtype=float)
    if p.ndim != 1 or not np.all((p >= 0.0) & (p <= 1.0)):
        raise ValueError(f"p_values must be a 1-D sequence in [0, 1], got {p!r}")
    m = p.size
    order = np.argsort(p, kind="stable")
    steps = m - np.arange(m)  # m - k + 1 for ranks k = 1..m
    adjusted_sorted = np.maximum.accumulate(np.minimum(1.0, steps * p[order]))
    level_sorted = alpha / steps
    retained = np.flatnonzero(adjusted_sorted > alpha)  # the step where the procedure stops
    if retained.size:
        level_sorted[retained[0]:] = level_sorted[retained[0]]
    p_adj = np.empty(m)
    p_adj[order] = adjusted_sorted
    alpha_test = np.empty(m)
    alpha_test[order] = level_sorted
    rejected = np.empty(m, dtype=bool)
    rejected[order] = adjusted_sorted <= alpha
    return HolmResult(p_adjusted=p_adj, rejected=rejected, alpha_test=alpha_test, alpha=float(alpha))


# ---- aggregation of a run: per metric, per group ------------------------------------------------


@dataclass(frozen=True, slots=True)
class MetricSummary:
    """Statistics of one metric over a set of episodes.

    Attributes
    ----------
    n : int
        Number of episodes with a finite value.
    mean, std, median : float
        Sample mean, sample standard deviation (``n - 1``; 0 for ``n = 1``) and median.
    worst : float
        Worst case in the metric's direction (:attr:`MetricSpec.worst`).
    ci_low, ci_high : float
        95 % percentile-bootstrap confidence interval of the mean.
    """

    n: int
    mean: float
    std: float
    median: float
    worst: float
    ci_low: float
    ci_high: float

    def as_dict(self) -> dict[str, float | int]:
        """Plain mapping of the statistics."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


#: Largest resample index array :func:`_resamples` keeps (``n_resamples x n`` entries).
_RESAMPLES_KEPT = 2_000_000


def _resamples(seed: int, n: int, n_resamples: int) -> NDArray[np.int64]:
    """The bootstrap's resample indices ``(n_resamples, n)``, ``default_rng(seed).integers(0, n, ...)``.

    Every metric of a group has the same sample size and seed, so the same draws: they are drawn
    once (kept for the last few sizes, read-only) rather than once per metric.
    """
    if n * n_resamples > _RESAMPLES_KEPT:
        return np.random.default_rng(seed).integers(0, n, size=(n_resamples, n))
    return _kept_resamples(seed, n, n_resamples)


@functools.lru_cache(maxsize=4)
def _kept_resamples(seed: int, n: int, n_resamples: int) -> NDArray[np.int64]:
    idx = np.random.default_rng(seed).integers(0, n, size=(n_resamples, n))
    idx.setflags(write=False)
    return idx


def bootstrap_ci(
    values: NDArray[np.float64], *, seed: int = 0, n_resamples: int = 2000, level: float = 0.95
) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval of the mean, from a seeded generator.

    Parameters
    ----------
    values : ndarray, shape (n,)
        Sample.
    seed : int
        Seed of :func:`numpy.random.default_rng` (the interval is reproducible).
    n_resamples : int
        Number of bootstrap resamples.
    level : float
        Confidence level.

    Returns
    -------
    (float, float)
        Lower and upper bounds; both equal the value for a single sample.
    """
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return (float("nan"), float("nan"))
    if x.size == 1:
        return (float(x[0]), float(x[0]))
    means = x[_resamples(seed, x.size, n_resamples)].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return (float(lo), float(hi))


def summarize_values(values: Sequence[float], worst: Worst, *, seed: int = 0) -> MetricSummary:
    """Aggregate the per-episode values of one metric (non-finite values are dropped).

    Parameters
    ----------
    values : sequence of float
        One value per episode.
    worst : {"max", "min", "absmax"}
        Direction of the worst case.
    seed : int
        Seed of the bootstrap.

    Returns
    -------
    MetricSummary
        The statistics (NaN everywhere and ``n = 0`` for an empty sample).

    Examples
    --------
    >>> s = summarize_values([1.0, 2.0, 3.0, 10.0], "max")
    >>> s.mean, s.median, s.worst
    (4.0, 2.5, 10.0)
    """
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        nan = float("nan")
        return MetricSummary(0, nan, nan, nan, nan, nan, nan)
    if worst == "max":
        w = float(x.max())
    elif worst == "min":
        w = float(x.min())
    else:
        w = float(x[np.argmax(np.abs(x))])
    lo, hi = bootstrap_ci(x, seed=seed)
    return MetricSummary(
        n=int(x.size),
        mean=float(x.mean()),
        std=float(x.std(ddof=1)) if x.size > 1 else 0.0,
        median=float(np.median(x)),
        worst=w,
        ci_low=lo,
        ci_high=hi,
    )


@dataclass(frozen=True, slots=True)
class GroupSummary:
    """Aggregated metrics of a group of episodes (the feasible or the infeasible ones).

    Attributes
    ----------
    n_episodes : int
        Episodes in the group (successful ones only).
    actuators : list of dict
        Per actuator, ``{metric: MetricSummary}``.
    episode : dict
        ``{metric: MetricSummary}`` of the per-episode metrics.
    """

    n_episodes: int
    actuators: list[dict[str, MetricSummary]] = field(default_factory=list)
    episode: dict[str, MetricSummary] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready mapping."""
        return {
            "n_episodes": self.n_episodes,
            "actuators": [{k: s.as_dict() for k, s in a.items()} for a in self.actuators],
            "episode": {k: s.as_dict() for k, s in self.episode.items()},
        }


def summarize_group(episodes: Sequence[EpisodeResult], n_actuators: int, *, seed: int = 0) -> GroupSummary:
    """Aggregate the metrics of a group of successful episodes.

    Parameters
    ----------
    episodes : sequence of EpisodeResult
        The group's episodes (each with ``n_actuators`` actuator metrics).
    n_actuators : int
        Number of actuators.
    seed : int
        Bootstrap seed.
    """
    acts = [
        {name: summarize_values([getattr(e.actuators[i], name) for e in episodes], spec.worst, seed=seed)
         for name, spec in METRICS.items()}
        for i in range(n_actuators)
    ]
    margins = [e.feasibility_margin for e in episodes if e.feasibility_margin is not None]
    worst = EPISODE_METRICS["feasibility_margin"].worst
    ep = {"feasibility_margin": summarize_values(margins, worst, seed=seed)}
    return GroupSummary(n_episodes=len(episodes), actuators=acts, episode=ep)


# ---- aggregation of a run: per controller -------------------------------------------------------


@dataclass(frozen=True)
class ControllerSummary:
    """Aggregated results of one controller.

    Attributes
    ----------
    controller : str
        Label.
    n_episodes, n_ok, n_failed, n_infeasible, n_terminated : int
        Episode counts (``n_infeasible`` counts successful episodes; ``n_terminated`` the failed
        episodes that the env terminated).
    feasible : GroupSummary
        Statistics over the successful, feasible episodes (the headline numbers).
    infeasible : GroupSummary
        Statistics over the successful, infeasible episodes, reported apart.
    failures : tuple of (int, str)
        ``(seed, reason)`` of every failed episode.
    failure_analyses : tuple of (int, bool, FailureAnalysis or None)
        ``(seed, feasible, analysis)`` of every failed episode, in the order of ``failures``.
    headline : dict
        The robustness figures (:func:`headline`): failures among the feasible episodes (count and
        share) and, over the finished feasible episodes, the mean violation shares (window and
        start) and the mean RMS error, pooled over the actuators.
    """

    controller: str
    n_episodes: int
    n_ok: int
    n_failed: int
    n_infeasible: int
    n_terminated: int
    feasible: GroupSummary
    infeasible: GroupSummary
    failures: tuple[tuple[int, str], ...] = ()
    failure_analyses: tuple[tuple[int, bool, FailureAnalysis | None], ...] = ()
    headline: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready mapping."""
        analyses = {seed: (feas, fa) for seed, feas, fa in self.failure_analyses}
        rows = []
        for seed, reason in self.failures:
            feas, fa = analyses.get(seed, (None, None))
            rows.append({"seed": seed, "reason": reason, "feasible": feas,
                         "failure": None if fa is None else fa.as_dict()})
        return {
            "controller": self.controller,
            "n_episodes": self.n_episodes,
            "n_ok": self.n_ok,
            "n_failed": self.n_failed,
            "n_infeasible": self.n_infeasible,
            "n_terminated": self.n_terminated,
            "headline": strict_json(self.headline),
            "feasible": strict_json(self.feasible.as_dict()),
            "infeasible": strict_json(self.infeasible.as_dict()),
            "failures": rows,
        }


def strict_json(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None``, recursively (strict JSON).

    A statistic of an empty sample is NaN; in a result file it is ``null``.
    """
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    return obj


def summarize_controller(
    label: str, episodes: Sequence[EpisodeResult], n_actuators: int, *, seed: int = 0
) -> ControllerSummary:
    """Aggregate one controller's episodes, keeping infeasible and failed ones apart."""
    ok = [e for e in episodes if e.status == "ok"]
    feas = [e for e in ok if e.feasible]
    infeas = [e for e in ok if not e.feasible]
    failed = [e for e in episodes if e.status != "ok"]
    return ControllerSummary(
        controller=label,
        n_episodes=len(episodes),
        n_ok=len(ok),
        n_failed=len(episodes) - len(ok),
        n_infeasible=len(infeas),
        n_terminated=sum(e.terminated for e in episodes),
        feasible=summarize_group(feas, n_actuators, seed=seed),
        infeasible=summarize_group(infeas, n_actuators, seed=seed),
        failures=tuple((e.seed, e.reason or "") for e in failed),
        failure_analyses=tuple((e.seed, e.feasible, e.failure) for e in failed),
        headline=headline(episodes),
    )


def _pooled_mean(eps: Sequence[EpisodeResult], name: str) -> float:
    vals = [getattr(a, name) for e in eps for a in e.actuators]
    vals = [v for v in vals if math.isfinite(v)]
    return float(np.mean(vals)) if vals else math.nan


def headline(episodes: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Robustness figures of one controller's episodes.

    Returns
    -------
    dict
        ``n_feasible`` (episodes with a margin >= 0, finished or not), ``n_failed_feasible`` and
        ``failed_feasible_share`` (-) among them, ``n_finished_feasible``; over the finished feasible
        episodes, pooled over actuators (mean of the per-episode, per-actuator values):
        ``z1_violation_fraction`` (window t >= transient), ``z1_violation_fraction_start``
        (t < transient), ``x3bar_violation_fraction``, ``x3bar_violation_fraction_start``,
        ``cavitation_fraction``, ``cavitation_fraction_start`` (-) and ``rmse`` (m); and
        ``n_failed_infeasible``.
    """
    feas = [e for e in episodes if e.feasible]
    fin = [e for e in feas if e.status == "ok"]
    n_fail = len(feas) - len(fin)
    out: dict[str, Any] = {
        "n_feasible": len(feas),
        "n_failed_feasible": n_fail,
        "failed_feasible_share": n_fail / len(feas) if feas else math.nan,
        "n_finished_feasible": len(fin),
        "n_failed_infeasible": sum(1 for e in episodes if not e.feasible and e.status != "ok"),
    }
    for name in ("z1_violation_fraction", "z1_violation_fraction_start", "x3bar_violation_fraction",
                 "x3bar_violation_fraction_start", "cavitation_fraction", "cavitation_fraction_start",
                 "rmse"):
        out[name] = _pooled_mean(fin, name)
    return out
