r"""Equal-effort tuning of a controller on Optuna: ``ehagym tune``.

Every controller is tuned by the same procedure for a sensor setting: one objective
(:func:`plant_costs`, :func:`score`) on one fixed set of training plants of
``ehagym/HydraulicArm-v0`` (:func:`training_plants`), one seeded sampler (Optuna's TPE), a
log-uniform box per controller shipped in ``configs/tuning/<controller>.yaml``, the same trial
budget, and a re-score of the best trials on held-out plants (:func:`heldout_plants`) from which
the winner is taken. Every episode runs through the harness's one episode loop, batched
(:func:`ehagym.evaluation.episode.run_batch`: each ask/tell batch's trials x training plants, and
each re-score, as vector envs whose compiled laws carry every trial's gains per env) and its
metrics (:mod:`ehagym.evaluation.metrics`), on one executor per study (a persistent pool of local
``spawn`` processes, or Ray).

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

One run at a time per ``out`` folder (:func:`ehagym.evaluation.lock.folder_lock`): a second
``tune`` on a folder whose study is running, ``--resume`` included, is refused and names the holder.

Output in ``out``: ``<controller>.journal`` (the Optuna journal storage: a later run with
``resume`` extends it), ``<controller>.yaml`` (the winner, loadable with
``ehagym.registry.make_controller(name, env, config=path)``) and ``<controller>.study.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import Field, ValidationInfo, field_validator
from pydantic.dataclasses import dataclass

from ehagym import registry
from ehagym.evaluation import executors
from ehagym.evaluation.episode import make_batches, run_batch
from ehagym.evaluation.lock import locks_folder
from ehagym.evaluation.metrics import SATURATION_LEVEL
from ehagym.evaluation.runner import (
    ControllerEntry,
    EpisodeResult,
    EpisodeTask,
    atomic_write_text,
    make_env,
)
from ehagym.physics.params import CONFIG, load_yaml, params_from_dict

__all__ = [
    "ENV_ID",
    "EVALUATION_SEEDS",
    "RL_VALIDATION",
    "HELDOUT_SEED_BASE",
    "TRAIN_SEED_BASE",
    "Box",
    "Plant",
    "TuneSettings",
    "add_arguments",
    "check_seeds_disjoint",
    "config_from_params",
    "edge_hits",
    "heldout_plants",
    "load_box",
    "plant_costs",
    "run",
    "run_study",
    "score",
    "training_plants",
]

#: The env every study tunes on.
ENV_ID = "ehagym/HydraulicArm-v0"

#: Seeds of the evaluations the harness reports (benchmarks, randomized tables, fresh-seed checks).
#: Tuning seeds must stay out of them: :func:`check_seeds_disjoint`.
EVALUATION_SEEDS: dict[str, range] = {
    "evaluate": range(0, 100),
    "randomized_benchmark": range(1000, 1100),
    "fresh_seeds": range(5000, 5200),
    "judging_round": range(6000, 6200),
    "tuned_judging": range(7000, 7200),
    "rl_paired_bench": range(8000, 8100),
    "rl_validation": range(50_000, 50_100),
    "protocol_final": range(3_000_000, 3_010_000),
}
#: The registry entry of the residual-RL validation seeds: ``ehagym train``'s EvalCallback and the
#: choice of the committed models use them; no training, tuning or other evaluation does.
RL_VALIDATION = "rl_validation"
#: First seed of the training plants (nominal and corners take the first four).
TRAIN_SEED_BASE = 100_000
#: First seed of the held-out re-score plants.
HELDOUT_SEED_BASE = 200_000

SETTINGS = ("ideal", "encoder8bit", "bench")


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
SAMPLERS = ("tpe", "cmaes")
_BOX_DIR = "tuning"


# ---- seeds and plants ---------------------------------------------------------------------------


def check_seeds_disjoint(seeds: Iterable[int], registry: Mapping[str, Iterable[int]] | None = None) -> None:
    """Raise if any tuning seed is also an evaluation seed.

    Parameters
    ----------
    seeds : iterable of int
        Seeds a study uses (training and held-out plants).
    registry : mapping, optional
        ``{name: seeds}`` of the evaluations (default :data:`EVALUATION_SEEDS`).

    Raises
    ------
    ValueError
        Naming the overlapping seeds and the evaluation they belong to.
    """
    registry = EVALUATION_SEEDS if registry is None else registry
    used = {int(s) for s in seeds}
    for name, eval_seeds in registry.items():
        common = sorted(used & {int(s) for s in eval_seeds})
        if common:
            raise ValueError(f"tuning seeds {common[:10]} overlap the evaluation seeds of {name!r}; "
                             f"tuning seeds must be >= {TRAIN_SEED_BASE} and outside {dict(registry)}")


@dataclasses.dataclass(frozen=True)
class Plant:
    """One training or held-out plant: env keyword arguments (without sensors/length) and a seed."""

    name: str
    env_kwargs: dict[str, Any]
    seed: int


def _nominal_values() -> dict[str, float]:
    from ehagym.scenario.randomization import nominal_draw

    nd = nominal_draw()
    vals = {k: float(nd["upper"][k]) for k in ("b", "beta_e", "beta_e_C_tl", "beta_e_K_q")}
    vals.update(m_payload=float(nd["m_payload"]), p_s=float(nd["p_s"]))
    return vals


def _corner(**values: float) -> dict[str, Any]:
    """A fixed plant of the ``paper_bounds`` ranges: every range collapsed to a point, no tip load."""
    point = {**_nominal_values(), **values}
    rz: dict[str, Any] = {"preset": "paper_bounds", "load_weights": [1.0, 0.0, 0.0, 0.0, 0.0]}
    rz.update({k: [v, v] for k, v in point.items()})
    return {"randomize": True, "randomization": rz}


#: The fixed corners of the training set (both actuators; unnamed values nominal). ``heavy``: low
#: supply, heavy payload and damping 2100 N s/m, feasible by 0.25 bar for the upper arm at that
#: supply over the paper's 10-s reference period (2150 N s/m is not); ``low_Kq``: the smallest
#: valve gain of the bounds; ``stiff``: the fastest plant (stiffest oil, largest valve gain, least
#: damping and leakage, light payload, high supply); ``stiff_low_Kq``: the stiffest oil with a low
#: valve gain ``beta_e K_q`` (so ``K_q`` is half the nominal one), low supply and the payload and
#: leakage of the held-out draw 200037, on which aggressive gains cavitate the upper actuator's
#: return chamber within 0.35 s while the default configs finish; its damping is the bounds' floor
#: (the draw has 1782 N s/m): the cavitation boundary lies between the two, so a configuration can
#: pass the corner at the draw's damping and fail the draw (docs/evaluation.md).
CORNERS: dict[str, dict[str, float]] = {
    "heavy": {"p_s": 38e5, "m_payload": 1.5, "b": 2100.0},
    "low_Kq": {"beta_e_K_q": 1e5},
    "stiff": {"beta_e": 3e8, "beta_e_K_q": 2e5, "b": 1500.0, "beta_e_C_tl": 5e-3, "m_payload": 0.5,
              "p_s": 42e5},
    "stiff_low_Kq": {"beta_e": 3e8, "beta_e_K_q": 1.08e5, "b": 1500.0, "beta_e_C_tl": 5.75e-3,
                     "m_payload": 1.06, "p_s": 39e5},
}


def _feasible_random(first_seed: int, n: int, episode_length: float) -> list[Plant]:
    """The first ``n`` seeds from ``first_seed`` on whose ``paper_bounds`` draw is feasible."""
    out: list[Plant] = []
    kw = {"randomize": "paper_bounds"}
    env = make_env(ENV_ID, {**kw, "episode_length": episode_length})
    try:
        s = first_seed
        while len(out) < n:
            _, info = env.reset(seed=s)
            if float(info["episode"]["feasibility_margin"]) > 0.0:
                out.append(Plant(f"random_{s}", dict(kw), s))
            s += 1
            if s - first_seed > 20 * n + 100:
                raise RuntimeError(f"fewer than {n} feasible paper_bounds draws from seed {first_seed}")
    finally:
        env.close()
    return out


def training_plants(n_random: int = 8, episode_length: float = 2.0, corners: bool = True) -> list[Plant]:
    """The fixed training plants: nominal, the :data:`CORNERS`, then ``n_random`` feasible draws.

    Seeds from :data:`TRAIN_SEED_BASE` on (nominal and corners: the first ``1 + len(CORNERS)``,
    which set only the sensor noise and encoder phase; random draws after them, skipping
    infeasible ones).
    """
    plants = [Plant("nominal", {"randomize": False}, TRAIN_SEED_BASE)]
    if corners:
        plants += [Plant(name, _corner(**vals), TRAIN_SEED_BASE + 1 + i)
                   for i, (name, vals) in enumerate(CORNERS.items())]
    plants += _feasible_random(TRAIN_SEED_BASE + 1 + len(CORNERS), n_random, episode_length)
    return plants


def heldout_plants(n: int = 32, episode_length: float = 3.0) -> list[Plant]:
    """``n`` feasible ``paper_bounds`` draws from :data:`HELDOUT_SEED_BASE` on (the re-score set)."""
    return _feasible_random(HELDOUT_SEED_BASE, n, episode_length)


# ---- settings, box, configs ---------------------------------------------------------------------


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
        Include the :data:`CORNERS`.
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
        Slot 0 is the controller's default config (:func:`default_params`) instead of a draw, and
        it is always among the re-scored candidates.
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


@dataclasses.dataclass(frozen=True)
class Box:
    """A controller's search box: ``params`` (``{low, high, log}`` or ``{choices}``) and edges."""

    controller: str
    params: dict[str, dict[str, Any]]
    structural_edges: dict[str, str]

    def distributions(self) -> dict[str, Any]:
        """Optuna distributions of the box."""
        import optuna

        out: dict[str, Any] = {}
        for name, p in self.params.items():
            if "choices" in p:
                out[name] = optuna.distributions.CategoricalDistribution(list(p["choices"]))
            else:
                out[name] = optuna.distributions.FloatDistribution(
                    float(p["low"]), float(p["high"]), log=bool(p.get("log", False)))
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"params": self.params, "structural_edges": self.structural_edges}


def box_dir() -> Path:
    """Folder of the shipped search boxes (``configs/tuning``, package ``ehagym.configs``)."""
    from ehagym.configs import ROOT

    return Path(str(ROOT / _BOX_DIR))


def load_box(controller: str, path: str | Path | None = None) -> Box:
    """Load and check ``configs/tuning/<controller>.yaml`` (or ``path``).

    Raises
    ------
    ValueError
        No box for ``controller`` (the available ones are listed), or a malformed entry.
    """
    declared = None
    if path is None and controller in registry.controller_names():
        declared = registry.factory(controller).box
    p = Path(path) if path is not None else Path(str(declared)) if declared is not None else (
        box_dir() / f"{controller}.yaml")
    if not p.is_file():
        avail = sorted(f.stem for f in box_dir().glob("*.yaml"))
        raise ValueError(f"no search box for controller {controller!r} ({p}); boxes exist for {avail}")
    data = load_yaml(p)
    params = dict(data.get("params") or {})
    for name, spec in params.items():
        if "choices" in spec:
            if not spec["choices"]:
                raise ValueError(f"{p}: params.{name}.choices is empty")
            continue
        lo, hi = float(spec["low"]), float(spec["high"])
        if not (0.0 < lo < hi and math.isfinite(hi)):
            raise ValueError(f"{p}: params.{name} needs 0 < low < high, got ({lo}, {hi})")
        if not spec.get("log", False):
            raise ValueError(f"{p}: params.{name} must be log-uniform (log: true)")
    edges = {str(k): str(v) for k, v in (data.get("structural_edges") or {}).items()}
    for key in edges:
        name, _, side = key.rpartition(".")
        if name not in params or side not in ("low", "high"):
            raise ValueError(f"{p}: structural edge {key!r} must be <param>.low or <param>.high "
                             f"of a box parameter {sorted(params)}")
    return Box(str(data.get("controller", controller)), params, edges)


def _reflected() -> tuple[float, float]:
    from ehagym.physics.coupled import load_arm_plant_params, reflected_masses

    return reflected_masses(load_arm_plant_params())


def _default_k_theta(controller: str) -> list[list[float]]:
    """Per-actuator ``k_theta`` of ``controller``'s default arm config (read off the built controller)."""
    env = make_env(ENV_ID, {})
    try:
        ctrl = registry.make_controller(controller, env)
        return [[float(v) for v in a.config.k_theta] for a in ctrl.actuators[:2]]
    finally:
        env.close()


def default_params(controller: str, box: Box) -> dict[str, Any]:
    """The point of ``box`` that is ``controller``'s default arm config (the warm start).

    ``m_model`` is ``paper`` when the default leaves it unset, ``reflected`` when it holds the
    reflected masses (to 1e-5); ``tau`` its common value; ``k_theta_scale`` 1.

    Raises
    ------
    ValueError
        If the default is not a point of the box (a value outside it, or unequal ``tau``).
    """
    env = make_env(ENV_ID, {})
    try:  # the configs the controller is built with on the nominal arm (per actuator)
        ctrl = registry.make_controller(controller, env)
    finally:
        env.close()
    if not hasattr(ctrl, "actuators"):  # a law of another package: its config holds the box's names
        return _plain_defaults(controller, ctrl, box)
    per = [a.config for a in ctrl.actuators[:2]]
    base = per[0]
    out: dict[str, Any] = {}
    for name, spec in box.params.items():
        if name == "m_model":
            ms = [c.m_model for c in per]
            if all(m is None for m in ms):
                out[name] = "paper"
            elif all(m is not None for m in ms) and np.allclose(ms, _reflected(), rtol=1e-5):
                out[name] = "reflected"
            else:
                raise ValueError(f"{controller}: default m_model {ms} is neither 'paper' nor 'reflected'")
        elif name == "tau":
            if len(set(base.tau)) != 1:
                raise ValueError(f"{controller}: default tau {base.tau} is not one value")
            out[name] = float(base.tau[0])
        elif name == "k_theta_scale":
            out[name] = 1.0
        else:
            out[name] = float(getattr(base, name))
        v = out[name]
        if "choices" not in spec and not spec["low"] <= v <= spec["high"]:
            raise ValueError(f"{controller}: default {name} = {v} is outside the box "
                             f"[{spec['low']}, {spec['high']}]")
    return out


def _plain_defaults(controller: str, ctrl: Any, box: Box) -> dict[str, Any]:
    """The warm start of a law whose box names are its config keys: the built controller's ``config``."""
    cfg = getattr(ctrl, "config", None)
    out: dict[str, Any] = {}
    for name in box.params:
        v = cfg.get(name) if isinstance(cfg, Mapping) else getattr(cfg, name, None)
        if v is None:
            raise ValueError(f"{controller}: the warm start needs the default of {name!r} (a 'config' "
                             "attribute of the built controller); or pass --set tune.warm_start=false")
        out[name] = v if isinstance(v, str) else float(v)
    return out


def config_from_params(controller: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """Controller config (for :func:`ehagym.registry.make_controller`) of one point of the box.

    ``m_model``: ``"paper"`` (the paper's ``m_1f, m_2f``: the env's nominal masses) or
    ``"reflected"`` (:func:`ehagym.physics.coupled.reflected_masses` of the nominal arm), per actuator;
    ``tau`` sets the three filter constants; ``k_theta_scale`` multiplies the default per-actuator
    ``k_theta``. Other names are config keys. A law that declares ``knobs``
    (:class:`ehagym.registry.ControllerFactory`) maps its points itself.
    """
    if controller in registry.controller_names():
        knobs = registry.factory(controller).knobs
        if knobs is not None:
            return dict(knobs(dict(params)))
    cfg: dict[str, Any] = {}
    per: list[dict[str, Any]] = [{}, {}]
    for name, v in params.items():
        if name == "m_model":
            if v not in ("paper", "reflected"):
                raise ValueError(f"m_model must be 'paper' or 'reflected', got {v!r}")
            masses = (None, None) if v == "paper" else _reflected()
            cfg["m_model"] = None
            for i in range(2):
                per[i]["m_model"] = None if masses[i] is None else float(masses[i])
        elif name == "tau":
            cfg["tau"] = [float(v)] * 3
        elif name == "k_theta_scale":
            for i, kt in enumerate(_default_k_theta(controller)):
                per[i]["k_theta"] = [float(v) * k for k in kt]
        else:
            cfg[name] = float(v) if isinstance(v, int | float) else v
    if any(per):
        cfg["per_actuator"] = per
    return cfg


# ---- objective ----------------------------------------------------------------------------------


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


def _objective_doc(settings: TuneSettings) -> str:
    s = settings
    return (f"J = mean_p c_p + {s.w_worst} max_p c_p + {s.w_tv} mean_p TV_p [V/s] + {s.w_pressure} "
            f"mean_p P_p; c_p = mean_i (rmse_i + {s.w_emax} e_max_i) [mm] over the actuators of a "
            f"finished plant (< {s.fail_cost}), {s.fail_cost} (2 - t_fail / T) for a failed one; "
            "TV_p: total variation of u per second, P_p: share of time outside the load-pressure "
            f"bounds, both over the finished plants; metric window t >= {s.transient} s")


# ---- evaluation of configs ----------------------------------------------------------------------


class _Evaluator:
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
        import sys

        self.executor.close(terminate=sys.exc_info()[0] is not None)

    def env_kwargs(self, plant: Plant, length: float) -> dict[str, Any]:
        return {**plant.env_kwargs, "sensors": self.setting, "episode_length": float(length),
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


# ---- the study ----------------------------------------------------------------------------------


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


def _ask_slot(study: Any, slot: int, seed: int, settings: TuneSettings, dists: Mapping[str, Any],
              fixed: Mapping[str, Any] | None = None, x0: Mapping[str, Any] | None = None) -> Any:
    """Ask the trial of ``slot`` (its stored parameters when ``fixed``)."""
    study.sampler = _sampler(seed, slot, settings, fixed, x0)
    trial = study.ask(fixed_distributions=dict(dists))
    trial.set_user_attr("slot", int(slot))
    return trial


def _storage(path: Path) -> Any:
    import optuna
    from optuna.storages.journal import JournalFileBackend

    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


def _meta(controller: str, setting: str, seed: int, settings: TuneSettings, box: Box,
          env_overrides: Mapping[str, Any]) -> dict[str, Any]:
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


def _open_study(path: Path, name: str, meta: Mapping[str, Any], resume: bool) -> Any:
    import optuna

    if path.exists() and not resume:
        raise ValueError(f"{path} exists: pass --resume to continue that study, or choose another --out")
    if resume and not path.is_file():
        raise ValueError(f"--resume: there is no study to continue in {path.parent} ({path.name} does not "
                         "exist); run without --resume to start one")
    _drop_torn_record(path)
    storage = _storage(path)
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


def edge_hits(params: Mapping[str, Any], box: Box, tol: float = 0.02) -> list[dict[str, Any]]:
    """Box parameters whose value lies within ``tol`` of the log box width of an edge.

    Returns
    -------
    list of dict
        ``{"param", "edge" ("low"/"high"), "value", "structural" (the declared reason or None),
        "inward" (the value moved 2x inward, kept inside the box)}``.
    """
    out = []
    for name, spec in box.params.items():
        if "choices" in spec or name not in params:
            continue
        lo, hi, v = math.log(spec["low"]), math.log(spec["high"]), math.log(float(params[name]))
        width = hi - lo
        for edge, e, inward in (("low", lo, 2.0), ("high", hi, 0.5)):
            if abs(v - e) <= tol * width:
                new = min(max(float(params[name]) * inward, spec["low"]), spec["high"])
                out.append({"param": name, "edge": edge, "value": float(params[name]),
                            "structural": box.structural_edges.get(f"{name}.{edge}"), "inward": new})
    return out


def _write_outputs(out: Path, controller: str, record: dict[str, Any], config: dict[str, Any]) -> None:
    head = (f"# {controller} tuned by `ehagym tune` (setting {record['setting']}, {record['n_trials']} "
            f"trials, seed {record['seed']}); study in {controller}.study.json\n")
    atomic_write_text(out / f"{controller}.yaml",
                      head + yaml.safe_dump({"controller": controller, **config}, sort_keys=False))
    atomic_write_text(out / f"{controller}.study.json", json.dumps(record, indent=1, allow_nan=False) + "\n")


@locks_folder("out", "ehagym tune")
def run_study(
    controller: str,
    setting: str,
    n_trials: int,
    seed: int,
    out: str | Path,
    *,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    resume: bool = False,
    settings: TuneSettings | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    box_path: str | Path | None = None,
) -> dict[str, Any]:
    """Run (or resume) a study and write its outputs into ``out``; return the ``study.json`` record.

    Parameters
    ----------
    controller : str
        Controller name of :mod:`agents` with a box in ``configs/tuning``.
    setting : {"ideal", "encoder8bit", "bench"}
        Sensor preset of :mod:`ehagym.scenario.sensors`.
    n_trials : int
        Slots of the study (a resumed study may be extended).
    seed : int
        Seed of the sampler.
    out : path
        Output folder.
    workers : int
        Local worker processes (1: this process).
    backend : {"local", "ray"}
        Executor of the episodes.
    ray_address : str or None
        Ray cluster address.
    resume : bool
        Continue the study in ``out``.
    settings : TuneSettings, optional
        Objective and procedure settings.
    env_overrides : mapping, optional
        Extra env keyword arguments for every episode (part of the objective).
    progress : bool
        Show a tqdm bar.
    box_path : path, optional
        Search box YAML instead of ``configs/tuning/<controller>.yaml``.
    """
    t_start = time.perf_counter()
    settings = settings or TuneSettings()
    env_overrides = dict(env_overrides or {})
    _check_args(controller, setting, n_trials, workers, backend, seed)
    box = load_box(controller, box_path)
    batch = settings.batch or workers
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ev = _Evaluator(controller, setting, settings, workers, backend, ray_address, env_overrides)
    try:
        train, held = _prepare_plants(ev, box)
        meta = _meta(controller, setting, seed, settings, box, env_overrides)
        meta["batch"] = batch
        storage_path = out / f"{controller}.journal"
        study = _open_study(storage_path, f"{controller}-{setting}", meta, resume)
        done = _run_trials(study, ev, box, train, n_trials, seed, batch, progress)
        t_rescore = time.perf_counter()
        rescore, winner, checks = _select(ev, box, done, n_trials, held)
        rescore_wall = time.perf_counter() - t_rescore
    finally:
        ev.close()

    trials_wall = float(study.user_attrs.get("wall_time_s", 0.0))
    record = {
        "controller": controller,
        "setting": setting,
        "env_id": ENV_ID,
        "n_trials": int(n_trials),
        "sampler": _sampler_doc(settings, batch),
        "seed": int(seed),
        "objective": {"formula": _objective_doc(settings), "settings": dataclasses.asdict(settings),
                      "env_overrides": env_overrides, "train_plants": [dataclasses.asdict(p) for p in train]},
        "box": box.to_dict(),
        "best_params": winner["params"],
        "best_value": float(winner["rescore_value"]),
        "best_train_value": float(winner["train_value"]),
        "best_slot": int(winner["slot"]),
        "winner_is_default": bool(winner.get("default", False)),
        "default": next(({"train_value": r["train_value"], "rescore_value": r["rescore_value"],
                          "failed_plants": r["failed_plants"], "params": r["params"]}
                         for r in rescore if r.get("default")), None),
        "edge_hits": [c for c in checks if c["verdict"] == "unexplained"],
        "edge_checks": checks,
        "structural_edges": box.structural_edges,
        "train_seeds": [p.seed for p in train],
        "heldout_seeds": [p.seed for p in held],
        "rescore": rescore,
        **_trial_counts(study),
        "n_feasible_trials": sum(1 for sl, t in done.items() if sl < n_trials and is_feasible(t)),
        "limits": {"enabled": settings.limits, "saturation_share": settings.saturation_limit,
                   "saturation_level": SATURATION_LEVEL, "tv_V_per_s": settings.tv_limit},
        "wall_time_s": trials_wall + rescore_wall,
        "wall_time_trials_s": trials_wall,
        "wall_time_rescore_s": rescore_wall,
        "wall_time_this_run_s": time.perf_counter() - t_start,
        "storage": storage_path.name,
    }
    _write_outputs(out, controller, record, config_from_params(controller, winner["params"]))
    return record


def _select(ev: _Evaluator, box: Box, done: Mapping[int, Any], n_trials: int,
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


def _trial_counts(study: Any) -> dict[str, int]:
    """``n_failed_trials`` (trials that failed) and ``n_stale_trials`` (a killed run's slots, asked again)."""
    trials = study.get_trials(deepcopy=False)
    stale = [bool(t.user_attrs.get("stale")) for t in trials]
    failed = sum(t.state.name == "FAIL" and not s for t, s in zip(trials, stale, strict=True))
    return {"n_failed_trials": failed, "n_stale_trials": sum(stale)}


def _sampler_doc(settings: TuneSettings, batch: int) -> dict[str, Any]:
    common = {"seed_per_slot": "SeedSequence([seed, slot])", "batch": batch,
              "slot_0": "default config" if settings.warm_start else "drawn"}
    if settings.sampler == "cmaes":
        return {"name": "CmaEsSampler", "x0": "default config",
                "sigma0": "optuna default (narrowest range / 6)", "categorical": "univariate TPESampler",
                "n_startup_trials": settings.n_startup, **common}
    return {"name": "TPESampler", "multivariate": True, "constant_liar": True,
            "n_startup_trials": settings.n_startup, **common}


def _check_args(controller: str, setting: str, n_trials: int, workers: int, backend: str,
                seed: int = 0) -> None:
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    if controller not in registry.controller_names():
        raise ValueError(f"unknown controller {controller!r}; valid names are {registry.controller_names()}")
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; valid settings are {list(SETTINGS)}")
    if n_trials < 1:
        raise ValueError(f"--trials must be >= 1, got {n_trials}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if backend not in ("local", "ray"):
        raise ValueError(f"unknown backend {backend!r}; valid backends are ['local', 'ray']")


def _prepare_plants(ev: _Evaluator, box: Box) -> tuple[list[Plant], list[Plant]]:
    """Training and held-out plants, checked: seeds disjoint, all feasible, the box buildable."""
    st = ev.settings
    train = training_plants(st.n_random, st.episode_length, st.corners)
    held = heldout_plants(st.rescore_plants, st.rescore_length)
    check_seeds_disjoint([p.seed for p in train] + [p.seed for p in held])
    # every plant must be feasible: an infeasible one would score every controller as failed
    for plants, length in ((train, st.episode_length), (held, st.rescore_length)):
        for p in plants:
            env = make_env(ENV_ID, ev.env_kwargs(p, length))
            _, info = env.reset(seed=p.seed)
            env.close()
            if not float(info["episode"]["feasibility_margin"]) > 0.0:
                raise ValueError(f"tuning plant {p.name} (seed {p.seed}) is infeasible")
    # a bad box point (unknown key, out of the config's range) raises here, before any worker starts
    probe = make_env(ENV_ID, ev.env_kwargs(train[0], st.episode_length))
    probe.reset(seed=train[0].seed)
    for pick in ("low", "high"):
        pt = {k: (d.choices[0] if hasattr(d, "choices") else getattr(d, pick))
              for k, d in box.distributions().items()}
        registry.make_controller(ev.controller, probe, config=config_from_params(ev.controller, pt))
    probe.close()
    return train, held


def _run_trials(study: Any, ev: _Evaluator, box: Box, train: Sequence[Plant], n_trials: int, seed: int,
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
            trials = {j: _ask_slot(study, j, seed, ev.settings, dists, stale.get(j), x0) for j in slots}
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


def _rescore(ev: _Evaluator, top: Sequence[Any], held: Sequence[Plant]) -> list[dict[str, Any]]:
    """Re-score the trials ``top`` on the held-out plants."""
    labels = {f"slot_{t.user_attrs['slot']}": t for t in top}
    res = ev.run({k: config_from_params(ev.controller, t.params) for k, t in labels.items()},
                 held, ev.settings.rescore_length)
    return [{"slot": int(t.user_attrs["slot"]), "train_value": float(t.value), "rescore_value": float(res[k]),
             "failed_plants": [p.name for p, c in zip(held, ev.last_costs[k], strict=True) if c["failed"]],
             "train_feasible": is_feasible(t),
             "rescore_constraints": constraints(ev.last_costs[k], ev.settings),
             "params": dict(t.params)} for k, t in labels.items()]


def edge_verdict(structural: str | None, relative_change: float | None, flat_tol: float) -> str:
    """``"structural"`` (declared edge), ``"flat"`` (2x inward within ``flat_tol``) or ``"unexplained"``."""
    if structural:
        return "structural"
    if relative_change is None or not math.isfinite(relative_change):
        return "unexplained"
    return "flat" if abs(relative_change) <= flat_tol else "unexplained"


def _check_edges(ev: _Evaluator, box: Box, winner: Mapping[str, Any],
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


def study_trials(out: str | Path, controller: str, setting: str) -> dict[int, tuple[dict[str, Any], float]]:
    """``{slot: (params, value)}`` of the complete trials of the study in ``out`` (for checks)."""
    import optuna

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    study = optuna.load_study(study_name=f"{controller}-{setting}",
                              storage=_storage(Path(out) / f"{controller}.journal"))
    return {int(t.user_attrs["slot"]): (dict(t.params), float(t.value))
            for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"}


# ---- command line -------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``ehagym tune``."""
    p.add_argument("--controller", required=True, help="controller to tune (pi, qlf_dob, blf_dsc)")
    p.add_argument("--setting", required=True, choices=SETTINGS, help="sensor setting")
    p.add_argument("--trials", type=int, required=True, help="number of trials (slots)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampler (default 0)")
    p.add_argument("--out", required=True, help="output folder (storage, <controller>.yaml, .study.json)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--backend", choices=("local", "ray"), default="local", help="episode executor")
    p.add_argument("--ray-address", default=None, help="address of a running Ray cluster")
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    p.add_argument("--box", default=None, help="search box YAML (default configs/tuning/<controller>.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="tune.<setting> (fields of TuneSettings), env.<kwarg>, eval.transient (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``ehagym tune``."""
    from ehagym.spec import env_kwarg_names, parse_overrides

    tune_keys = [f.name for f in dataclasses.fields(TuneSettings)]
    sections = {"env": env_kwarg_names(ENV_ID), "eval": ["transient"], "tune": tune_keys}
    d = parse_overrides(args.overrides, sections)
    env, tune = d.get("env", {}), dict(d.get("tune", {}))
    if "transient" in d.get("eval", {}):
        tune["transient"] = d["eval"]["transient"]
    settings = TuneSettings.from_dict(tune)
    rec = run_study(args.controller, args.setting, args.trials, args.seed, args.out,
                    workers=args.workers, backend=args.backend, ray_address=args.ray_address,
                    resume=args.resume, settings=settings, env_overrides=env,
                    progress=not args.no_progress, box_path=args.box)
    print(json.dumps({k: rec[k] for k in ("controller", "setting", "n_trials", "best_value", "best_params",
                                          "edge_hits", "wall_time_s")}, indent=1))
    print(f"wrote {Path(args.out) / (args.controller + '.yaml')} and {args.controller}.study.json")
    return 0
