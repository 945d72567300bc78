"""The ranking rule of a setting's controllers and its verdict file.

Ranking rule
------------
For two controllers A and B of a setting, on one metric (lower is better for every metric), A is
ranked above B only if both hold:

1. **Final test.** The paired percentile-bootstrap interval of ``mean(B - A)`` over the final-test
   plants, Holm-corrected over the setting's family of comparisons, excludes zero on A's side
   (``lo > 0``).
2. **Restarts.** A's worst restart winner beats B's best restart winner on the selection set:
   ``max(selection_J of A's restarts) < min(selection_J of B's restarts)``. The restarts are
   compared on the tuning objective J for every metric: the condition asks whether the search
   found A better than B however its restarts fell, which is a property of the tuning, not of
   one metric.

B is ranked above A by the same rule with the roles swapped; otherwise the pair is
``"not separated"``.

Metrics and plants
------------------
``J``           the per-plant tuning cost, over every feasible final plant (a failed plant has a
                cost of its own); ``actuator`` is ``None``.
``rmse``, ``e_max``, ``sigma_e``  per actuator (0, 1), over the feasible plants **both**
                controllers finish [m].
``failed_share``  the share of failed plants, over every feasible plant: the paired test is on
                the 0/1 failure indicators; ``actuator`` is ``None``.

The family of a setting is every (pair, metric, actuator) comparison of its verdict file. One set of
plant resamples is drawn for the whole family (:mod:`ehagym.evaluation.stats`): from
``numpy.random.default_rng(resample_seed)`` with ``resamples`` rows, both recorded in the file's
``protocol``. Each comparison gets a two-sided bootstrap p-value
(:func:`~ehagym.evaluation.stats.bootstrap_p_value`) and Holm's step-down at family-wise
``alpha`` = 0.05 (:func:`~ehagym.evaluation.stats.holm`). A pair's ``"ci"`` is the percentile
interval at its **Holm-adjusted level** ``ci_level = 1 - alpha_test`` (``alpha / (m - k + 1)`` for its
rank ``k`` among the ``m`` p-values, capped at the step where Holm stopped), not at 95 %. The final
test separates the pair when Holm rejects (``p_holm <= alpha``) **and** that interval lies on one side
of zero; the two agree except at ties on the boundary, where requiring both keeps the rule
conservative.

Per-plant file
--------------
One JSON file per controller and setting holds the final test's per-plant values
(:class:`PerPlant`), one entry per plant in the same plant order for every controller::

    {"format_version": 1, "controller": "pi", "setting": "bench", "n_actuators": 2,
     "seeds": [int, ...],                      # plant seeds
     "feasible": [bool, ...],                  # the plant admits a solution (a plant property)
     "failed": [bool, ...],                    # the episode ended early
     "J": [float | null, ...],                 # per-plant cost (null where infeasible)
     "rmse": [[float, float] | null, ...],     # per actuator [m]; null where failed or infeasible
     "e_max": [...], "sigma_e": [...],         # per actuator [m]
     "saturation_share": [...],                # share of the window with |u| >= 0.99 u_max [-]
     "tv": [...],                              # total variation of u per second [V/s]
     "x3bar_violation_share": [...]}           # share outside the load-pressure bounds [-]

A single entry inside a per-actuator row may also be ``null`` (not computed).

Verdict file
------------
:func:`build_verdict` gives the dict written to ``docs/results/verdicts/<setting>.json``:
``setting``, ``protocol`` (the caller's ``restarts``, ``trials_per_restart``, ``batch``,
``train_seeds``, ``selection_seeds``, ``final_seeds``, ``limits``; and ``resamples``,
``resample_seed``, ``correction``, ``family_level``, ``ci``, ``bootstrap`` and ``numpy`` (the
version that drew the resamples) written here), ``controllers`` (``config``, ``restarts``,
``final`` (means computed from the per-plant file), ``per_plant``) and ``pairs``.
Each pair holds ``a``, ``b``, ``metric``, ``actuator``, ``diff_b_minus_a``, ``ci``,
``restarts_separated`` (bool: either controller's worst restart winner beats the other's best),
``verdict`` (``"a"``, ``"b"`` or ``"not separated"``), and the details ``n_plants``, ``p_value``,
``p_holm``, ``ci_level``, ``ci_winner`` and ``restarts_winner`` (``"a"``, ``"b"`` or ``None``).
:func:`validate_verdict` checks that schema and :func:`recompute_verdicts` recomputes every pair
and every ``final`` block from the per-plant files.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ehagym.evaluation.stats import (
    bootstrap_indices,
    bootstrap_p_value,
    holm,
    paired_bootstrap_means,
    percentile_ci,
)

__all__ = [
    "ACTUATOR_METRICS",
    "DEFAULT_ALPHA",
    "DEFAULT_RESAMPLES",
    "FINAL_ACTUATOR_KEYS",
    "MIN_RESAMPLES",
    "NOT_SEPARATED",
    "PER_PLANT_FORMAT",
    "VERDICT_METRICS",
    "PerPlant",
    "build_verdict",
    "compare_family",
    "final_summary",
    "load_per_plant",
    "load_verdict",
    "recompute_verdicts",
    "restarts_winner",
    "save_per_plant",
    "save_verdict",
    "validate_verdict",
]

#: Metrics of the ranking rule, in the order of a verdict file.
VERDICT_METRICS = ("J", "rmse", "e_max", "sigma_e", "failed_share")
#: Ranking metrics compared per actuator.
ACTUATOR_METRICS = ("rmse", "e_max", "sigma_e")
#: Per-actuator values of a per-plant file (and of a controller's ``final`` block).
FINAL_ACTUATOR_KEYS = ("rmse", "e_max", "sigma_e", "saturation_share", "tv", "x3bar_violation_share")
#: Resamples of a verdict's bootstrap.
DEFAULT_RESAMPLES = 10_000
#: Fewest resamples a verdict file may record.
MIN_RESAMPLES = 10_000
#: Family-wise error rate of the Holm correction.
DEFAULT_ALPHA = 0.05
#: Layout version of a per-plant file.
PER_PLANT_FORMAT = 1
#: The verdict of a pair the rule does not separate.
NOT_SEPARATED = "not separated"

PROTOCOL_KEYS = ("restarts", "trials_per_restart", "batch", "train_seeds", "selection_seeds", "final_seeds",
                 "limits", "resamples", "correction")
FINAL_KEYS = ("J", "failed_share", *FINAL_ACTUATOR_KEYS)
PAIR_KEYS = ("a", "b", "metric", "actuator", "diff_b_minus_a", "ci", "restarts_separated", "verdict")
_CI_DOC = ("percentile bootstrap interval of mean(B - A) over the final plants at the pair's Holm-adjusted "
           "level ci_level = 1 - alpha_test (Holm's per-step level alpha / (m - k + 1) for the pair's rank k "
           "among the family's m p-values, capped at the step where the procedure stopped)")
_BOOTSTRAP_DOC = ("one draw of plant indices for the whole family, "
                  "numpy.random.default_rng(resample_seed).integers(0, n_plants, (resamples, n_plants)) over "
                  "the feasible final plants; a comparison defined on a subset of plants averages the "
                  "resampled plants of that subset")


# ---- per-plant values -------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class PerPlant:
    """Final-test values of one controller, one entry per plant (the per-plant file in memory).

    Attributes
    ----------
    seeds : ndarray of int64, shape (n,)
        Plant seeds.
    feasible : ndarray of bool, shape (n,)
        Whether the plant is feasible (a property of the plant, the same for every controller).
    failed : ndarray of bool, shape (n,)
        Whether the episode ended early.
    J : ndarray, shape (n,)
        Per-plant cost; NaN where not defined.
    actuator : dict of str to ndarray, shape (n, n_actuators)
        The :data:`FINAL_ACTUATOR_KEYS` per plant and actuator, in SI units; NaN where failed or
        not computed.
    controller : str
        Name of the controller (informational).
    setting : str
        Name of the setting (informational).
    """

    seeds: NDArray[np.int64]
    feasible: NDArray[np.bool_]
    failed: NDArray[np.bool_]
    J: NDArray[np.float64]
    actuator: dict[str, NDArray[np.float64]]
    controller: str = ""
    setting: str = ""

    @property
    def n_plants(self) -> int:
        """Number of plants."""
        return int(self.seeds.size)

    @property
    def n_actuators(self) -> int:
        """Number of actuators."""
        return int(self.actuator["rmse"].shape[1])

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PerPlant:
        """Read the JSON form of a per-plant file (the module docstring gives the layout).

        Raises
        ------
        ValueError
            On another format version, a missing key, or lists of unequal length.
        """
        if d.get("format_version") != PER_PLANT_FORMAT:
            raise ValueError(f"per-plant format_version {d.get('format_version')!r} is not supported; "
                             f"this ehagym reads {PER_PLANT_FORMAT}")
        missing = [k for k in ("seeds", "feasible", "failed", "J", *FINAL_ACTUATOR_KEYS) if k not in d]
        if missing:
            raise ValueError(f"per-plant file misses {missing}")
        n = len(d["seeds"])
        bad = [k for k in ("feasible", "failed", "J", *FINAL_ACTUATOR_KEYS) if len(d[k]) != n]
        if bad:
            raise ValueError(f"per-plant lists {bad} do not have one entry per seed ({n})")
        rows = [r for k in FINAL_ACTUATOR_KEYS for r in d[k] if r is not None]
        if "n_actuators" in d:
            n_act = int(d["n_actuators"])
        elif rows:
            n_act = len(rows[0])
        else:
            raise ValueError("per-plant file has no per-actuator row and no 'n_actuators'")
        actuator = {k: _rows(d[k], n_act, k) for k in FINAL_ACTUATOR_KEYS}
        seeds = np.array([int(s) for s in d["seeds"]], dtype=np.int64)
        if np.unique(seeds).size != n:
            raise ValueError("per-plant seeds repeat")
        return cls(seeds=seeds, feasible=np.array(d["feasible"], dtype=bool),
                   failed=np.array(d["failed"], dtype=bool), J=_floats(d["J"]), actuator=actuator,
                   controller=str(d.get("controller", "")), setting=str(d.get("setting", "")))

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (NaN written as ``null``; a row of NaN as one ``null``)."""
        out: dict[str, Any] = {"format_version": PER_PLANT_FORMAT, "controller": self.controller,
                               "setting": self.setting, "n_actuators": self.n_actuators,
                               "seeds": [int(s) for s in self.seeds],
                               "feasible": [bool(x) for x in self.feasible],
                               "failed": [bool(x) for x in self.failed], "J": [_num(x) for x in self.J]}
        for k in FINAL_ACTUATOR_KEYS:
            out[k] = [None if not np.isfinite(r).any() else [_num(x) for x in r] for r in self.actuator[k]]
        return out

    def values(self, metric: str, actuator: int | None = None) -> NDArray[np.float64]:
        """Per-plant values a comparison on ``metric`` uses; NaN on the plants it leaves out.

        Parameters
        ----------
        metric : str
            One of :data:`VERDICT_METRICS`.
        actuator : int or None
            Actuator index for the :data:`ACTUATOR_METRICS`; ``None`` otherwise.

        Returns
        -------
        ndarray, shape (n,)
            ``J`` and the 0/1 failure indicator on the feasible plants; a tracking index on the
            feasible plants this controller finished.
        """
        _check_metric(metric, actuator, self.n_actuators)
        if metric == "J":
            v = self.J
            keep = self.feasible
        elif metric == "failed_share":
            v = self.failed.astype(float)
            keep = self.feasible
        else:
            v = self.actuator[metric][:, actuator]
            keep = self.feasible & ~self.failed
        return np.where(keep, v, np.nan)


def _floats(xs: Sequence[Any]) -> NDArray[np.float64]:
    return np.array([np.nan if x is None else float(x) for x in xs], dtype=float)


def _rows(rows: Sequence[Any], n_act: int, key: str) -> NDArray[np.float64]:
    out = np.full((len(rows), n_act), np.nan)
    for i, r in enumerate(rows):
        if r is None:
            continue
        if len(r) != n_act:
            raise ValueError(f"per-plant {key!r} row {i} has {len(r)} actuators, expected {n_act}")
        out[i] = _floats(r)
    return out


def _num(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _check_metric(metric: str, actuator: int | None, n_act: int) -> None:
    if metric not in VERDICT_METRICS:
        raise ValueError(f"unknown metric {metric!r}; the ranking metrics are {VERDICT_METRICS}")
    if metric in ACTUATOR_METRICS:
        if not isinstance(actuator, int) or not 0 <= actuator < n_act:
            raise ValueError(f"metric {metric!r} needs an actuator in 0..{n_act - 1}, got {actuator!r}")
    elif actuator is not None:
        raise ValueError(f"metric {metric!r} is not per actuator; actuator must be None, got {actuator!r}")


def load_per_plant(path: str | os.PathLike[str]) -> PerPlant:
    """Load a per-plant file (:meth:`PerPlant.from_dict`)."""
    return PerPlant.from_dict(json.loads(Path(path).read_text(encoding="utf-8")))


def save_per_plant(per_plant: PerPlant, path: str | os.PathLike[str]) -> None:
    """Write a per-plant file atomically (strict JSON, NaN as ``null``)."""
    from ehagym.evaluation.results import atomic_write_text

    atomic_write_text(path, json.dumps(per_plant.to_dict(), indent=1, allow_nan=False) + "\n")


def final_summary(per_plant: PerPlant) -> dict[str, Any]:
    """A controller's ``final`` block: means over the final plants.

    ``J`` and ``failed_share`` are means over the feasible plants; every per-actuator value is the
    mean over the feasible plants the controller finished (where the value is present).

    Parameters
    ----------
    per_plant : PerPlant
        The controller's final-test values.

    Returns
    -------
    dict
        ``J``, ``failed_share``, one list per :data:`FINAL_ACTUATOR_KEYS` entry (one value per
        actuator, ``None`` where no plant holds one), ``n_feasible`` and ``n_finished``.
    """
    feas = per_plant.feasible
    done = feas & ~per_plant.failed
    out: dict[str, Any] = {"J": _mean(per_plant.J[feas]),
                           "failed_share": _mean(per_plant.failed[feas].astype(float))}
    for k in FINAL_ACTUATOR_KEYS:
        out[k] = [_mean(per_plant.actuator[k][done, i]) for i in range(per_plant.n_actuators)]
    out["n_feasible"] = int(feas.sum())
    out["n_finished"] = int(done.sum())
    return out


def _mean(x: NDArray[np.float64]) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else None


# ---- the rule ---------------------------------------------------------------------------------------------


def restarts_winner(
    restarts_a: Sequence[Mapping[str, Any]], restarts_b: Sequence[Mapping[str, Any]]
) -> str | None:
    """Which controller's restarts are separated from the other's on the selection set.

    Parameters
    ----------
    restarts_a, restarts_b : sequence of mapping
        Restart records of A and B, each with ``selection_J`` (the restart winner's J on the
        selection set).

    Returns
    -------
    {"a", "b"} or None
        ``"a"`` when ``max(selection_J of A) < min(selection_J of B)`` (A's worst restart winner
        beats B's best), ``"b"`` for the converse, ``None`` when the restarts overlap.

    Examples
    --------
    >>> restarts_winner([{"selection_J": 1.0}, {"selection_J": 1.2}], [{"selection_J": 1.3}])
    'a'
    >>> restarts_winner([{"selection_J": 1.0}, {"selection_J": 1.4}], [{"selection_J": 1.3}]) is None
    True
    """
    ja = [float(r["selection_J"]) for r in restarts_a]
    jb = [float(r["selection_J"]) for r in restarts_b]
    if not ja or not jb:
        raise ValueError("both controllers need at least one restart record")
    if max(ja) < min(jb):
        return "a"
    if max(jb) < min(ja):
        return "b"
    return None


def _plant_set(per_plant: Mapping[str, PerPlant]) -> tuple[NDArray[np.bool_], int]:
    names = list(per_plant)
    if len(names) < 2:
        raise ValueError(f"a family needs at least two controllers, got {names}")
    ref = per_plant[names[0]]
    for n in names[1:]:
        pp = per_plant[n]
        if pp.seeds.shape != ref.seeds.shape or not np.array_equal(pp.seeds, ref.seeds):
            raise ValueError(f"controllers {names[0]!r} and {n!r} were not run on the same plants "
                             "in the same order")
        if not np.array_equal(pp.feasible, ref.feasible):
            raise ValueError(f"controllers {names[0]!r} and {n!r} disagree on which plants are feasible")
        if pp.n_actuators != ref.n_actuators:
            raise ValueError(f"controllers {names[0]!r} and {n!r} have different actuator counts")
    return ref.feasible, ref.n_actuators


def compare_family(
    per_plant: Mapping[str, PerPlant],
    restarts: Mapping[str, Sequence[Mapping[str, Any]]],
    *,
    pairs: Sequence[tuple[str, str]] | None = None,
    metrics: Sequence[str] = VERDICT_METRICS,
    n_resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
    alpha: float = DEFAULT_ALPHA,
) -> list[dict[str, Any]]:
    """Apply the ranking rule to a setting's family of comparisons (the verdict file's ``pairs``).

    Parameters
    ----------
    per_plant : mapping of str to PerPlant
        Final-test values per controller, all on the same plants in the same order.
    restarts : mapping of str to sequence of mapping
        Restart records per controller (each with ``selection_J``).
    pairs : sequence of (str, str), optional
        ``(a, b)`` pairs to compare; default every pair of ``per_plant``'s controllers in its order.
    metrics : sequence of str
        Metrics of :data:`VERDICT_METRICS`; the per-actuator ones are compared on every actuator.
    n_resamples : int
        Bootstrap resamples (drawn once for the family).
    seed : int
        Seed of the resamples' generator.
    alpha : float
        Family-wise error rate of the Holm correction.

    Returns
    -------
    list of dict
        One entry per (pair, metric, actuator), in that nesting order, with the keys of the module
        docstring (``diff_b_minus_a`` and ``ci`` in the metric's SI unit, ``None`` where undefined).
        A comparison defined on fewer than two plants gets ``p_value`` 1 and no interval.
    """
    feasible, n_act = _plant_set(per_plant)
    names = list(per_plant)
    pairs = list(itertools.combinations(names, 2)) if pairs is None else [tuple(p) for p in pairs]
    keep = np.flatnonzero(feasible)
    if keep.size == 0:
        raise ValueError("no feasible plant to compare on")
    idx = bootstrap_indices(keep.size, n_resamples, seed)
    rows: list[dict[str, Any]] = []
    boots: list[NDArray[np.float64]] = []
    for a, b in pairs:
        if a == b:
            raise ValueError(f"pair ({a!r}, {b!r}) compares a controller with itself")
        for name in (a, b):
            if name not in per_plant or name not in restarts:
                raise ValueError(f"controller {name!r} lacks per-plant values or restart records")
        r_win = restarts_winner(restarts[a], restarts[b])
        for metric in metrics:
            for act in (range(n_act) if metric in ACTUATOR_METRICS else (None,)):
                d = (per_plant[b].values(metric, act) - per_plant[a].values(metric, act))[keep]
                n = int(np.isfinite(d).sum())
                bm = paired_bootstrap_means(d, idx) if n >= 2 else np.full(n_resamples, np.nan)
                boots.append(bm)
                rows.append({"a": a, "b": b, "metric": metric, "actuator": act,
                             "diff_b_minus_a": float(np.nanmean(d)) if n else None, "n_plants": n,
                             "p_value": bootstrap_p_value(bm), "restarts_winner": r_win})
    h = holm([r["p_value"] for r in rows], alpha=alpha)
    for r, bm, p_adj, rej, a_test in zip(rows, boots, h.p_adjusted, h.rejected, h.alpha_test, strict=True):
        lo, hi = percentile_ci(bm, 1.0 - float(a_test))
        ci_win = None
        if rej and lo > 0.0:
            ci_win = "a"
        elif rej and hi < 0.0:
            ci_win = "b"
        r_win = r.pop("restarts_winner")
        r.update({"ci": [_num(lo), _num(hi)], "restarts_separated": r_win is not None,
                  "verdict": ci_win if ci_win is not None and ci_win == r_win else NOT_SEPARATED,
                  "p_holm": float(p_adj), "ci_level": 1.0 - float(a_test), "ci_winner": ci_win,
                  "restarts_winner": r_win})
    return rows


def build_verdict(
    setting: str,
    protocol: Mapping[str, Any],
    controllers: Mapping[str, Mapping[str, Any]],
    per_plant: Mapping[str, PerPlant],
    *,
    pairs: Sequence[tuple[str, str]] | None = None,
    n_resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
    alpha: float = DEFAULT_ALPHA,
) -> dict[str, Any]:
    """The verdict file of a setting, from the per-plant values and the restart records.

    Parameters
    ----------
    setting : str
        Setting name (``ideal``, ``encoder8bit``, ``bench``).
    protocol : mapping
        ``restarts``, ``trials_per_restart``, ``batch``, ``train_seeds``, ``selection_seeds``,
        ``final_seeds`` and ``limits`` (extra keys are kept); ``resamples``, ``resample_seed``,
        ``correction``, ``family_level``, ``ci``, ``bootstrap`` and ``numpy`` are written here (a
        given ``resamples`` must equal ``n_resamples``).
    controllers : mapping of str to mapping
        Per controller: ``config`` (``"config:<path>"``), ``restarts`` (records with ``seed`` and
        ``selection_J``) and ``per_plant`` (path of its per-plant file); extra keys are kept and
        ``final`` is computed (:func:`final_summary`).
    per_plant : mapping of str to PerPlant
        The per-plant values of the same controllers.
    pairs, n_resamples, seed, alpha
        As in :func:`compare_family`.

    Returns
    -------
    dict
        The verdict file's content (strict JSON: no NaN).
    """
    if set(controllers) != set(per_plant):
        raise ValueError(f"controllers {sorted(controllers)} and per-plant values {sorted(per_plant)} differ")
    if n_resamples < MIN_RESAMPLES:
        raise ValueError(f"a verdict needs >= {MIN_RESAMPLES} resamples, got {n_resamples}")
    if "resamples" in protocol and int(protocol["resamples"]) != n_resamples:
        raise ValueError(f"protocol resamples {protocol['resamples']} != n_resamples {n_resamples}")
    names = list(controllers)
    rows = compare_family({n: per_plant[n] for n in names}, {n: controllers[n]["restarts"] for n in names},
                          pairs=pairs, n_resamples=n_resamples, seed=seed, alpha=alpha)
    proto = {**protocol, "resamples": int(n_resamples), "resample_seed": int(seed),
             "correction": {"method": "holm", "alpha": float(alpha), "family_size": len(rows),
                            "family": "every (pair, metric, actuator) in pairs"},
             "family_level": 1.0 - float(alpha), "ci": _CI_DOC, "bootstrap": _BOOTSTRAP_DOC,
             "numpy": np.__version__}
    ctrl = {n: {**controllers[n], "restarts": [dict(r) for r in controllers[n]["restarts"]],
                "final": final_summary(per_plant[n]), "per_plant": str(controllers[n]["per_plant"])}
            for n in names}
    out = {"setting": setting, "protocol": proto, "controllers": ctrl, "pairs": rows}
    validate_verdict(out)
    return out


# ---- files ------------------------------------------------------------------------------------------------


def _is_num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _num_or_none(x: Any) -> bool:
    return x is None or _is_num(x)


def _protocol_errors(proto: Any) -> list[str]:
    if not isinstance(proto, Mapping):
        return ["'protocol' is not an object"]
    errs = [f"protocol misses {k!r}" for k in PROTOCOL_KEYS if k not in proto]
    n_res = proto.get("resamples", MIN_RESAMPLES)
    if not (isinstance(n_res, int) and not isinstance(n_res, bool) and n_res >= MIN_RESAMPLES):
        errs.append(f"protocol 'resamples' must be an int >= {MIN_RESAMPLES}, got {n_res!r}")
    if "resample_seed" in proto and not isinstance(proto["resample_seed"], int):
        errs.append("protocol 'resample_seed' is not an int")
    return errs


def _controller_errors(name: str, c: Any, n_restarts: Any, n_act: list[int]) -> list[str]:
    where = f"controllers[{name!r}]"
    if not isinstance(c, Mapping):
        return [f"{where} is not an object"]
    errs = [f"{where} misses {k!r}" for k in ("config", "restarts", "final", "per_plant") if k not in c]
    if not str(c.get("config", "config:")).startswith("config:"):
        errs.append(f"{where}['config'] must read 'config:<path>'")
    if "per_plant" in c and not isinstance(c["per_plant"], str):
        errs.append(f"{where}['per_plant'] is not a path string")
    rs = c.get("restarts", [])
    if not isinstance(rs, list) or not rs:
        errs.append(f"{where}['restarts'] must be a non-empty list")
        rs = []
    elif isinstance(n_restarts, int) and len(rs) != n_restarts:
        errs.append(f"{where} has {len(rs)} restarts, the protocol says {n_restarts}")
    for i, r in enumerate(rs):
        if not isinstance(r, Mapping) or "seed" not in r or not _is_num(r.get("selection_J")):
            errs.append(f"{where}['restarts'][{i}] needs 'seed' and a finite 'selection_J'")
    fin = c.get("final", {})
    if not isinstance(fin, Mapping):
        return [*errs, f"{where}['final'] is not an object"]
    for k in FINAL_KEYS:
        v = fin.get(k)
        if k not in fin:
            errs.append(f"{where}['final'] misses {k!r}")
        elif k not in FINAL_ACTUATOR_KEYS:
            if not _num_or_none(v):
                errs.append(f"{where}['final'][{k!r}] is not a number")
        elif not isinstance(v, list) or not all(_num_or_none(x) for x in v):
            errs.append(f"{where}['final'][{k!r}] must be a list of numbers (one per actuator)")
        elif not n_act:
            n_act.append(len(v))
        elif len(v) != n_act[0]:
            errs.append(f"{where}['final'][{k!r}] has {len(v)} actuators, expected {n_act[0]}")
    return errs


def _pair_errors(i: int, p: Any, ctrls: Mapping[str, Any], n_act: int) -> list[str]:
    where = f"pairs[{i}]"
    if not isinstance(p, Mapping):
        return [f"{where} is not an object"]
    miss = [k for k in PAIR_KEYS if k not in p]
    if miss:
        return [f"{where} misses {miss}"]
    errs = [f"{where}[{k!r}] = {p[k]!r} is not a controller of the file"
            for k in ("a", "b") if p[k] not in ctrls]
    if p["a"] == p["b"]:
        errs.append(f"{where} compares {p['a']!r} with itself")
    try:
        _check_metric(p["metric"], p["actuator"], n_act)
    except ValueError as e:
        errs.append(f"{where}: {e}")
    if not _num_or_none(p["diff_b_minus_a"]):
        errs.append(f"{where}['diff_b_minus_a'] is not a number")
    ci = p["ci"]
    if not (isinstance(ci, list) and len(ci) == 2 and all(_num_or_none(x) for x in ci)):
        errs.append(f"{where}['ci'] must be [lo, hi]")
    elif None not in ci and ci[0] > ci[1]:
        errs.append(f"{where}['ci'] has lo > hi")
    if not isinstance(p["restarts_separated"], bool):
        errs.append(f"{where}['restarts_separated'] is not a bool")
    if p["verdict"] not in ("a", "b", NOT_SEPARATED):
        errs.append(f"{where}['verdict'] must be 'a', 'b' or {NOT_SEPARATED!r}, got {p['verdict']!r}")
    return errs


def validate_verdict(d: Any) -> None:
    """Check a verdict dict against the verdict file's schema (the module docstring).

    Extra keys are allowed everywhere; the keys listed there must be present with the right types,
    every controller must list the protocol's number of restarts, and no comparison may repeat.

    Raises
    ------
    ValueError
        Listing every problem found.
    """
    if not isinstance(d, Mapping):
        raise ValueError("invalid verdict file: not a JSON object")
    errs = [f"missing key {k!r}" for k in ("setting", "protocol", "controllers", "pairs") if k not in d]
    if errs:
        raise ValueError("invalid verdict file: " + "; ".join(errs))
    if not isinstance(d["setting"], str):
        errs.append("'setting' is not a string")
    errs += _protocol_errors(d["protocol"])
    n_restarts = d["protocol"].get("restarts") if isinstance(d["protocol"], Mapping) else None
    ctrls = d["controllers"]
    if not isinstance(ctrls, Mapping) or len(ctrls) < 2:
        errs.append("'controllers' must be an object of at least two controllers")
        ctrls = {}
    n_act: list[int] = []
    for name, c in ctrls.items():
        errs += _controller_errors(name, c, n_restarts, n_act)
    pairs = d["pairs"]
    if not isinstance(pairs, list):
        errs.append("'pairs' is not a list")
        pairs = []
    seen: set[tuple[Any, ...]] = set()
    for i, p in enumerate(pairs):
        errs += _pair_errors(i, p, ctrls, n_act[0] if n_act else 2)
        if isinstance(p, Mapping):
            key = tuple(p.get(k) for k in ("a", "b", "metric", "actuator"))
            if key in seen:
                errs.append(f"pairs[{i}] repeats {key}")
            seen.add(key)
    if errs:
        raise ValueError("invalid verdict file: " + "; ".join(errs))


def load_verdict(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load and validate a verdict file (:func:`validate_verdict`)."""
    d = json.loads(Path(path).read_text(encoding="utf-8"))
    validate_verdict(d)
    return d


def save_verdict(verdict: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Validate and write a verdict file atomically (strict JSON)."""
    from ehagym.evaluation.results import atomic_write_text

    validate_verdict(verdict)
    atomic_write_text(path, json.dumps(verdict, indent=1, allow_nan=False) + "\n")


def _unique(xs: Iterable[Any]) -> list[Any]:
    return list(dict.fromkeys(xs))


def _same(x: Any, y: Any, rel: float, abs_: float) -> bool:
    if isinstance(x, list) and isinstance(y, list):
        return len(x) == len(y) and all(_same(u, v, rel, abs_) for u, v in zip(x, y, strict=True))
    if _is_num(x) and _is_num(y):
        return math.isclose(float(x), float(y), rel_tol=rel, abs_tol=abs_)
    return x == y


def recompute_verdicts(
    verdict: Mapping[str, Any],
    per_plant_loader: Callable[[str], PerPlant | Mapping[str, Any]],
    *,
    rel_tol: float = 1e-9,
    abs_tol: float = 1e-12,
) -> list[str]:
    """Recompute every pair and every ``final`` block of a verdict from its per-plant files.

    The family is rebuilt from the file: its pairs and metrics in the order they first appear,
    ``protocol["resamples"]``, ``protocol["resample_seed"]`` and the correction's ``alpha``.

    Parameters
    ----------
    verdict : mapping
        A verdict file's content (validated first).
    per_plant_loader : callable
        Maps a controller's ``per_plant`` path (as written in the file) to its :class:`PerPlant`
        or to the per-plant file's JSON dict; :func:`load_per_plant` when the paths resolve from
        the working folder.
    rel_tol, abs_tol : float
        Tolerances on the numbers (the verdicts, winners and booleans must match exactly).

    Returns
    -------
    list of str
        One line per mismatch; empty when the file is what its per-plant values give.
    """
    validate_verdict(verdict)
    proto = verdict["protocol"]
    ctrls = verdict["controllers"]
    pp: dict[str, PerPlant] = {}
    for name, c in ctrls.items():
        v = per_plant_loader(c["per_plant"])
        pp[name] = v if isinstance(v, PerPlant) else PerPlant.from_dict(v)
    pairs = _unique((p["a"], p["b"]) for p in verdict["pairs"])
    metrics = _unique(p["metric"] for p in verdict["pairs"])
    corr = proto["correction"]
    alpha = float(corr.get("alpha", DEFAULT_ALPHA)) if isinstance(corr, Mapping) else DEFAULT_ALPHA
    rows = compare_family(pp, {n: c["restarts"] for n, c in ctrls.items()}, pairs=pairs, metrics=metrics,
                          n_resamples=int(proto["resamples"]), seed=int(proto.get("resample_seed", 0)),
                          alpha=alpha)
    out: list[str] = []
    if isinstance(corr, Mapping) and "family_size" in corr and corr["family_size"] != len(rows):
        out.append(f"protocol correction family_size {corr['family_size']} != {len(rows)} comparisons")
    for name, c in ctrls.items():
        for k, v in final_summary(pp[name]).items():
            if k in c["final"] and not _same(c["final"][k], v, rel_tol, abs_tol):
                out.append(f"controllers[{name!r}]['final'][{k!r}] = {c['final'][k]!r}, recomputed {v!r}")
    want = {(r["a"], r["b"], r["metric"], r["actuator"]): r for r in rows}
    have = {(p["a"], p["b"], p["metric"], p["actuator"]): p for p in verdict["pairs"]}
    out += [f"pair {k} is missing from the file" for k in want if k not in have]
    for k, p in have.items():
        r = want.get(k)
        if r is None:
            out.append(f"pair {k} is not a comparison of the rule")
            continue
        for field, v in r.items():
            if field in p and not _same(p[field], v, rel_tol, abs_tol):
                out.append(f"pair {k} {field} = {p[field]!r}, recomputed {v!r}")
    return out
