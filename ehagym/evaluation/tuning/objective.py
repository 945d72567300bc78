r"""The objective of a study: the settings, J of a config on a plant set, the limits as constraints.

A config runs on every plant of a set as one batch of episodes (:class:`Evaluator`, on the study's
one executor). Each plant gives its terms (:func:`plant_costs`); J sums them over the set
(:func:`score`); the actuator limits are not terms of J but constraints of the search, each
feasible at ``<= 0`` (:func:`constraints`, :func:`is_feasible`). :class:`TuneSettings` holds the
weights, the limits and the procedure's other budget-independent settings.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from pydantic import Field, ValidationInfo, field_validator
from pydantic.dataclasses import dataclass

from ehagym.evaluation import executors
from ehagym.evaluation.episode import make_batches, run_batch
from ehagym.evaluation.runner import ControllerEntry, EpisodeResult, EpisodeTask, make_env
from ehagym.evaluation.tuning.plants import ENV_ID, SETTING_KWARGS, Plant
from ehagym.physics.params import CONFIG, params_from_dict

__all__ = ["SAMPLERS", "TV_LIMIT", "Evaluator", "TuneSettings", "constraints", "is_feasible", "objective_doc",
           "plant_costs", "score"]


def _tv_limit() -> float:
    from ehagym.physics.params import EHAParams

    p = EHAParams()
    return 4.0 * p.u_max / (2.0 * math.pi * p.T_sv)


#: Chatter limit of the search [V/s]: ``4 u_max / (2 pi T_sv)`` = 530.5 V/s at Table I's valve
#: (``u_max`` = 10 V, ``T_sv`` = 12 ms). A command reversing between ``+-u_max`` at ``f`` Hz has a
#: total variation of ``4 u_max f`` per second; the spool, a first-order lag of ``T_sv``, follows a
#: command only up to its corner ``1 / (2 pi T_sv)`` = 13.3 Hz and averages what is faster. A law
#: whose TV(u) exceeds full-stroke reversals at the valve's corner is a relay the valve filters,
#: not a command it executes (docs/evaluation.md).
TV_LIMIT = _tv_limit()
#: The samplers a study may use (``tune.sampler``).
SAMPLERS = ("tpe", "cmaes")


_POS = {"gt": 0.0, "allow_inf_nan": False}
_NONNEG = {"ge": 0.0, "allow_inf_nan": False}


@dataclass(config=CONFIG)
class TuneSettings:
    """Budget-independent settings of a study (``--set tune.<field>=value``); part of the objective.

    Attributes
    ----------
    episode_length : float
        Training episode length [s].
    transient : float
        Initial transient excluded from the metrics [s].
    n_random : int
        Random training plants besides the nominal one and the corners.
    corners : bool
        Include the :data:`~ehagym.evaluation.tuning.plants.CORNERS`.
    rescore_plants : int
        Held-out plants of the re-score.
    rescore_length : float
        Held-out episode length [s].
    top_k : int
        Best trials re-scored beside the default config (slot 0 with ``warm_start``); the winner is
        the best re-score.
    n_startup : int
        Random (seeded) trials before TPE models the history (TPE only).
    sampler : {"tpe", "cmaes"}
        ``tpe``: multivariate TPE with constant liar. ``cmaes``: CMA-ES on the continuous
        dimensions started at the default config (``x0``, needs ``warm_start``), the categorical
        ``m_model`` drawn by a seeded univariate TPE beside it.
    batch : int
        Slots asked, evaluated and told together (0: the number of workers). Part of the
        reproducibility key: the same seed and batch give the same study.
    w_emax, w_worst : float
        Weight of ``e_max`` beside the RMS error, and of the worst plant beside the mean [-].
    w_tv : float
        Weight of the total variation of ``u`` [mm per V/s].
    w_pressure : float
        Weight of the share of time outside the load-pressure bounds [mm].
    fail_cost : float
        Cost of a failed plant at its failure time 0 is ``2 fail_cost``, at the end ``fail_cost``
        [mm]; finished plants are capped below ``fail_cost``.
    edge_tol : float
        An edge hit: within this share of the log box width of an edge [-].
    flat_tol : float
        An edge hit is flat when the 2x-inward value re-scores within this share [-].
    warm_start : bool
        Slot 0 is the controller's default config
        (:func:`~ehagym.evaluation.tuning.box.default_params`) instead of a draw, and it is always
        among the re-scored candidates.
    limits : bool
        The actuator limits are constraints of the search, not penalties (:func:`constraints`):
        a trial whose command, on any training plant and any actuator, sits at the valve limit
        (``saturation_share``) more than ``saturation_limit`` of the window, or whose total
        variation ``u_total_variation`` exceeds ``tv_limit``, is infeasible. The sampler learns the
        infeasible region (Optuna's trial constraints; CMA-ES does not use them in its search and
        Optuna warns so) and candidates and winners are feasible trials only.
    saturation_limit : float
        Largest share of the metric window with ``|u| >= 0.99 u_max`` [-].
    tv_limit : float
        Largest window TV(u) of an actuator [V/s]; default :data:`TV_LIMIT`.
    """

    episode_length: float = Field(2.0, **_POS, description="training episode length [s]")
    transient: float = Field(0.5, **_NONNEG, description="initial transient excluded [s]")
    n_random: int = Field(8, strict=True, ge=0, description="random training plants")
    corners: bool = Field(True, strict=True, description="include the corners")
    rescore_plants: int = Field(32, strict=True, ge=1, description="held-out plants of the re-score")
    rescore_length: float = Field(3.0, **_POS, validate_default=True,
                                  description="held-out episode length [s]")
    top_k: int = Field(5, strict=True, ge=1, description="best trials re-scored")
    n_startup: int = Field(20, strict=True, ge=0, description="random trials before TPE")
    batch: int = Field(0, strict=True, ge=0, description="slots asked together (0: the workers)")
    w_emax: float = Field(0.5, **_NONNEG, description="weight of e_max [-]")
    w_worst: float = Field(0.5, **_NONNEG, description="weight of the worst plant [-]")
    w_tv: float = Field(1e-3, **_NONNEG, description="weight of TV(u) [mm per V/s]")
    w_pressure: float = Field(10.0, **_NONNEG, description="weight of the pressure-bound share [mm]")
    fail_cost: float = Field(1000.0, **_POS, description="cost of a failed plant [mm]")
    edge_tol: float = Field(0.02, **_NONNEG, description="edge-hit tolerance [share of the log width]")
    flat_tol: float = Field(0.02, **_NONNEG, description="flat edge-hit tolerance [-]")
    warm_start: bool = Field(True, strict=True, description="slot 0 is the default config")
    sampler: str = Field("tpe", description="Optuna sampler of every study (SAMPLERS)")
    limits: bool = Field(True, strict=True, description="actuator limits are constraints of the search")
    saturation_limit: float = Field(0.05, ge=0.0, le=1.0, allow_inf_nan=False,
                                    description="largest share of the window with |u| >= 0.99 u_max [-]")
    tv_limit: float = Field(TV_LIMIT, **_POS, description="largest TV(u) of an actuator [V/s]")

    @field_validator("rescore_length")
    @classmethod
    def _transient_shorter(cls, v: float, info: ValidationInfo) -> float:
        tr, length = info.data.get("transient"), info.data.get("episode_length")
        if tr is not None and length is not None and tr >= min(length, v):
            raise ValueError(f"the transient ({tr} s) must be shorter than episode_length and rescore_length")
        return v

    @field_validator("sampler")
    @classmethod
    def _known_sampler(cls, v: str, info: ValidationInfo) -> str:
        if v not in SAMPLERS:
            raise ValueError(f"tune.sampler must be one of {list(SAMPLERS)}, got {v!r}")
        if v == "cmaes" and not info.data.get("warm_start", True):
            raise ValueError("tune.sampler=cmaes starts at the default config: it needs tune.warm_start=true")
        return v

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TuneSettings:
        """Build from ``{field: value}`` (errors: :class:`ehagym.spec.SpecError` naming the field)."""
        return params_from_dict(cls, dict(d), where="tune")


# ---- J and the constraints ----------------------------------------------------------------------


def plant_costs(
    results: Sequence[EpisodeResult], settings: TuneSettings, n_total: int
) -> list[dict[str, Any]]:
    """Per-plant terms of the objective, in the order of ``results``.

    A finished plant: ``c = mean_i (rmse_i + w_emax e_max_i)`` [mm] over the actuators (capped
    just below ``fail_cost``), its mean TV(u) [V/s] and its mean share of time outside the
    load-pressure bounds. A failed plant: ``c = fail_cost (2 - n_steps / n_total)``, so it costs
    more than any finished one and less the later it failed.
    """
    out = []
    for r in results:
        if r.status == "ok" and r.actuators:
            c = float(np.mean([1e3 * (a.rmse + settings.w_emax * a.e_max) for a in r.actuators]))
            tv = float(np.mean([a.u_total_variation for a in r.actuators]))
            xv = [a.x3bar_violation_fraction for a in r.actuators]
            pv = float(np.mean([0.0 if not math.isfinite(x) else x for x in xv]))
            cap = math.nextafter(settings.fail_cost, 0.0)
            sat = [a.saturation_share for a in r.actuators]
            out.append({"seed": r.seed, "failed": False, "cost": min(c, cap), "tv": tv, "pressure": pv,
                        "tv_max": float(max(a.u_total_variation for a in r.actuators)),
                        "saturation": float(max(0.0 if not math.isfinite(x) else x for x in sat))})
        else:
            frac = min(1.0, r.n_steps / max(n_total, 1))
            out.append({"seed": r.seed, "failed": True, "cost": settings.fail_cost * (2.0 - frac),
                        "tv": 0.0, "pressure": 0.0, "tv_max": 0.0, "saturation": 0.0, "reason": r.reason})
    return out


def constraints(costs: Sequence[Mapping[str, Any]], settings: TuneSettings) -> list[float]:
    """The search's constraints, each feasible at ``<= 0``: ``[saturation - limit, TV - limit]``.

    The largest saturation share [-] and the largest TV(u) [V/s] over the finished plants and
    their actuators, less ``settings.saturation_limit`` and ``settings.tv_limit`` (plants that
    failed carry no metrics; their cost is the objective's).
    """
    fin = [x for x in costs if not x["failed"]]
    sat = max((x["saturation"] for x in fin), default=0.0)
    tv = max((x["tv_max"] for x in fin), default=0.0)
    return [float(sat - settings.saturation_limit), float(tv - settings.tv_limit)]


def is_feasible(trial: Any) -> bool:
    """A complete trial within the actuator limits (a trial without constraints counts as within)."""
    c = trial.user_attrs.get("constraints")
    return c is None or all(v <= 0.0 for v in c)


def score(costs: Sequence[Mapping[str, Any]], settings: TuneSettings) -> float:
    """The objective: ``mean_p c_p + w_worst max_p c_p + w_tv TV + w_pressure P``.

    ``TV`` and ``P`` are the means over the finished plants of the per-plant TV(u) [V/s] and
    pressure-bound share (0 when none finished).
    """
    c = np.array([x["cost"] for x in costs], dtype=float)
    fin = [x for x in costs if not x["failed"]]
    tv = float(np.mean([x["tv"] for x in fin])) if fin else 0.0
    pv = float(np.mean([x["pressure"] for x in fin])) if fin else 0.0
    return float(c.mean() + settings.w_worst * c.max() + settings.w_tv * tv + settings.w_pressure * pv)


def objective_doc(settings: TuneSettings) -> str:
    """The formula of J with the weights of ``settings`` (``study.json``'s ``objective.formula``)."""
    s = settings
    return (f"J = mean_p c_p + {s.w_worst} max_p c_p + {s.w_tv} mean_p TV_p [V/s] + {s.w_pressure} "
            f"mean_p P_p; c_p = mean_i (rmse_i + {s.w_emax} e_max_i) [mm] over the actuators of a "
            f"finished plant (< {s.fail_cost}), {s.fail_cost} (2 - t_fail / T) for a failed one; "
            "TV_p: total variation of u per second, P_p: share of time outside the load-pressure "
            f"bounds, both over the finished plants; metric window t >= {s.transient} s")


# ---- J of configs on a plant set ----------------------------------------------------------------


class Evaluator:
    """Runs labelled configs on a plant set as batched episodes on the study's one executor."""

    def __init__(self, controller: str, setting: str, settings: TuneSettings, workers: int,
                 backend: str, ray_address: str | None, env_overrides: Mapping[str, Any]) -> None:
        self.controller, self.setting, self.settings = controller, setting, settings
        self.workers, self.backend, self.ray_address = workers, backend, ray_address
        self.env_overrides = dict(env_overrides)
        env = make_env(ENV_ID, {**self.env_overrides})
        self.dt = float(env.unwrapped.dt)
        env.close()
        #: the study's one pool (spawned on the first batch that needs it, reused by every batch)
        self.executor = executors.open_executor(workers, backend, ray_address)

    def close(self) -> None:
        """Stop the study's worker processes (at once when an error or a stop is in flight)."""
        self.executor.close(terminate=sys.exc_info()[0] is not None)

    def env_kwargs(self, plant: Plant, length: float) -> dict[str, Any]:
        """Env keyword arguments of ``plant`` in the study's setting, episodes of ``length`` s."""
        return {**plant.env_kwargs, **SETTING_KWARGS[self.setting], "episode_length": float(length),
                **self.env_overrides}

    def run(self, configs: Mapping[str, dict[str, Any]], plants: Sequence[Plant],
            length: float) -> dict[str, float]:
        """``{label: score}`` of each config on ``plants`` (episodes of ``length`` s), all in batches."""
        tasks = [
            EpisodeTask(ENV_ID, self.env_kwargs(p, length),
                        ControllerEntry(label, "spec", self.controller, cfg), p.seed,
                        self.settings.transient, None)
            for label, cfg in configs.items() for p in plants
        ]
        batches = make_batches(tasks, self.executor.parallel)
        got = {(o.result.controller, o.result.seed): o.result
               for batch in self.executor.map(run_batch, batches) for o in batch}
        self.last_results = {label: [got[(label, p.seed)] for p in plants] for label in configs}
        n_total = int(round(length / self.dt))
        self.last_costs = {
            label: plant_costs([got[(label, p.seed)] for p in plants], self.settings, n_total)
            for label in configs
        }
        return {label: score(c, self.settings) for label, c in self.last_costs.items()}
