"""The winner of a study: its best trials re-scored on held-out plants, its edge hits checked.

The ``top_k`` best feasible trials (and the default config, slot 0 with ``warm_start``, wherever it
is within the limits) run on the held-out plants; the best re-score wins. Each winner parameter on
an edge of the box is re-scored 2x inward unless the edge is declared structural
(:func:`ehagym.evaluation.tuning.box.edge_verdict`).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

from ehagym.evaluation.tuning.box import Box, config_from_params, edge_hits, edge_verdict
from ehagym.evaluation.tuning.objective import Evaluator, constraints, is_feasible
from ehagym.evaluation.tuning.plants import Plant

__all__ = ["select_winner"]


def select_winner(ev: Evaluator, box: Box, done: Mapping[int, Any], n_trials: int,
                  held: Sequence[Plant]) -> tuple[list[dict[str, Any]], dict[str, Any], list[dict[str, Any]]]:
    """Re-score the top trials (and the default) on the held-out plants: ``(rescore, winner, edges)``."""
    settings = ev.settings
    pool = [t for s, t in done.items() if s < n_trials]
    feasible = [t for t in pool if is_feasible(t)]
    if not feasible:
        warnings.warn(f"{ev.controller} ({ev.setting}): no trial within the actuator limits; the candidates "
                      "are the best infeasible ones (the record says so)", stacklevel=2)
    top = sorted(feasible or pool, key=lambda t: (t.value, t.user_attrs["slot"]))[: settings.top_k]
    if (settings.warm_start and 0 in done and all(t.user_attrs["slot"] != 0 for t in top)
            and (is_feasible(done[0]) or not feasible)):
        top.append(done[0])  # the default config is a candidate wherever it is within the limits
    rescore = _rescore(ev, top, held)
    for r in rescore:
        r["default"] = bool(settings.warm_start and r["slot"] == 0)
    winner = min(rescore, key=lambda r: (r["rescore_value"], r["slot"]))
    return rescore, winner, _check_edges(ev, box, winner, held)


def _rescore(ev: Evaluator, top: Sequence[Any], held: Sequence[Plant]) -> list[dict[str, Any]]:
    """Re-score the trials ``top`` on the held-out plants."""
    labels = {f"slot_{t.user_attrs['slot']}": t for t in top}
    res = ev.run({k: config_from_params(ev.controller, t.params) for k, t in labels.items()},
                 held, ev.settings.rescore_length)
    return [{"slot": int(t.user_attrs["slot"]), "train_value": float(t.value), "rescore_value": float(res[k]),
             "failed_plants": [p.name for p, c in zip(held, ev.last_costs[k], strict=True) if c["failed"]],
             "train_feasible": is_feasible(t),
             "rescore_constraints": constraints(ev.last_costs[k], ev.settings),
             "params": dict(t.params)} for k, t in labels.items()]


def _check_edges(ev: Evaluator, box: Box, winner: Mapping[str, Any],
                 held: Sequence[Plant]) -> list[dict[str, Any]]:
    """Edge hits of the winner, each re-scored 2x inward unless its edge is structural."""
    best = winner["params"]
    checks = edge_hits(best, box, ev.settings.edge_tol)
    moved = {f"edge_{i}": config_from_params(ev.controller, {**best, c["param"]: c["inward"]})
             for i, c in enumerate(checks) if not c["structural"]}
    scores = ev.run(moved, held, ev.settings.rescore_length) if moved else {}
    for i, c in enumerate(checks):
        rel = None
        if f"edge_{i}" in scores:
            c["inward_rescore"] = float(scores[f"edge_{i}"])
            rel = c["relative_change"] = float(scores[f"edge_{i}"] / winner["rescore_value"] - 1.0)
        c["verdict"] = edge_verdict(c["structural"], rel, ev.settings.flat_tol)
    return checks
