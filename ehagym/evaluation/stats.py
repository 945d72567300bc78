"""Paired bootstrap statistics over plants and the Holm-Bonferroni correction of a family.

The unit of a comparison is the **plant**: every controller of a setting is evaluated on the same
final-test plants, so a comparison of two controllers is paired, and the bootstrap resamples
plants (with replacement) and recomputes the mean of the per-plant difference ``B - A``.

Resampling scheme
-----------------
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
---------------------
:func:`bootstrap_p_value` is the two-sided percentile-bootstrap p-value of "mean difference = 0":
``2 min(share of resampled means <= 0, share >= 0)``, floored at ``1 / (n_resamples + 1)`` (a finite
number of resamples cannot show a smaller one) and capped at 1. :func:`holm` applies Holm's
step-down to a family of such p-values and gives, besides the adjusted p-values, the per-test
level at which a comparison's interval is taken (:class:`HolmResult`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "HolmResult",
    "bootstrap_indices",
    "bootstrap_p_value",
    "holm",
    "paired_bootstrap_means",
    "percentile_ci",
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
