"""The episode loop: one controller on one seed's episode, and its metrics.

:func:`run_episode` rolls a controller out against an env made and checked by
:func:`ehagym.spec.make_env` (like SB3's ``evaluate_policy``): :func:`ehagym.evaluation.runner.evaluate`,
``ehagym reproduce`` and the tuning studies (:mod:`ehagym.evaluation.tune`) run every episode
through it and compute their indices with :mod:`ehagym.evaluation.metrics`. Its unit of work is a picklable
:class:`EpisodeTask`, so it runs the same in this process, in a worker process or on Ray.
"""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ehagym.evaluation.controllers import ControllerEntry, build_controller
from ehagym.evaluation.failures import FailureAnalysis, FailureTrace, analyze_failure, failure_reason
from ehagym.evaluation.metrics import (
    DEFAULT_TRANSIENT,
    ActuatorMetrics,
    EpisodeTrace,
    actuator_metrics,
    episode_feasibility_margin,
)
from ehagym.spec import _import_envs, available_envs, make_env

__all__ = [
    "EpisodeOutcome",
    "EpisodeResult",
    "EpisodeTask",
    "available_envs",
    "make_env",
    "run_controller",
    "run_episode",
]


@dataclass(frozen=True)
class EpisodeResult:
    """Outcome of one controller on one seed.

    Attributes
    ----------
    controller : str
        Controller label.
    seed : int
        Episode seed.
    status : {"ok", "failed"}
        ``failed``: the controller raised, returned a non-finite action, the plant state became
        non-finite, or the env terminated the episode (end stop, cavitation); ``reason`` says
        which. Failed episodes are never aggregated.
    reason : str or None
        Why it failed.
    n_steps : int
        Control steps run.
    terminated : bool
        The env terminated the episode early (a physical limit), rather than truncating it.
    termination_reason : str or None
        The env's ``info["termination_reason"]`` when terminated (``"end_stop"``, ...).
    feasibility_margin : float or None
        The episode's feasibility margin (min over the episode; ``None`` if not reported).
    feasible : bool
        ``feasibility_margin`` is absent or ``>= 0``.
    actuators : tuple of ActuatorMetrics
        Metrics per actuator (empty if failed, except for a terminated episode whose window
        held samples: then the metrics of the part that ran).
    wall_time_s : float
        Wall-clock time of the episode (not part of equality).
    failure : FailureAnalysis or None
        For a failed episode: when, on which actuator, why, and what saturated first before it
        (:mod:`ehagym.evaluation.failures`); ``None`` for a successful one (and in result files
        written before the harness analysed failures).
    controller_counts : dict of str to int
        Events the controller counted in the episode (its ``counts()``, when it has one: e.g. a
        residual policy's non-finite outputs replaced by the base command); empty otherwise.
    """

    controller: str
    seed: int
    status: Literal["ok", "failed"]
    reason: str | None
    n_steps: int
    terminated: bool
    feasibility_margin: float | None
    feasible: bool
    actuators: tuple[ActuatorMetrics, ...] = ()
    termination_reason: str | None = None
    wall_time_s: float = field(default=0.0, compare=False)
    failure: FailureAnalysis | None = None
    controller_counts: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping (floats round-trip exactly)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["actuators"] = [_json_floats(a.as_dict()) for a in self.actuators]
        d["feasibility_margin"] = _json_float(self.feasibility_margin)
        d["failure"] = None if self.failure is None else self.failure.as_dict()
        d["controller_counts"] = dict(self.controller_counts)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> EpisodeResult:
        """Inverse of :meth:`to_dict`; also reads files without the newer keys (they take defaults)."""
        known = {f.name for f in dataclasses.fields(ActuatorMetrics)}
        acts = tuple(
            ActuatorMetrics(**{k: (math.nan if v is None else float(v)) for k, v in a.items() if k in known})
            for a in d["actuators"]
        )
        fa = d.get("failure")
        return cls(
            controller=d["controller"],
            seed=int(d["seed"]),
            status=d["status"],
            reason=d["reason"],
            n_steps=int(d["n_steps"]),
            terminated=bool(d["terminated"]),
            feasibility_margin=d["feasibility_margin"],
            feasible=bool(d["feasible"]),
            actuators=acts,
            termination_reason=d.get("termination_reason"),
            wall_time_s=float(d.get("wall_time_s", 0.0)),
            failure=None if fa is None else FailureAnalysis.from_dict(fa),
            controller_counts={str(k): int(v) for k, v in (d.get("controller_counts") or {}).items()},
        )


@dataclass(frozen=True)
class EpisodeTask:
    """Everything a worker needs to run one (controller, seed) episode (picklable)."""

    env_id: str
    env_kwargs: dict[str, Any]
    entry: ControllerEntry
    seed: int
    transient: float
    t_end: float | None
    record: bool = False
    max_steps: int = 10_000_000


@dataclass
class EpisodeOutcome:
    """Result of :func:`run_episode`, with the recorded signals when asked for."""

    result: EpisodeResult
    trace: EpisodeTrace | None = None
    log: dict[str, Any] | None = None


def _json_float(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _json_floats(d: Mapping[str, float]) -> dict[str, float | None]:
    return {k: _json_float(v) for k, v in d.items()}


def _actuator_v(env: Any, n_act: int) -> np.ndarray:
    """Area ratio ``A_b / A_a`` of each actuator from the env's nominal parameters."""
    params = getattr(env.unwrapped, "nominal_actuator_params", None)
    if params is None:
        raise AttributeError("env.unwrapped must expose nominal_actuator_params (see docs/design.md)")
    return np.array([float(p.A_b / p.A_a) for p in params][:n_act])


def _collect(infos: list[Mapping[str, Any]], key: str, sub: str | None = None) -> np.ndarray | None:
    """Stack ``info[key]`` (or ``info[key][sub]``) over steps; ``None`` if absent."""
    rows = []
    for info in infos:
        v = info.get(key)
        if sub is not None:
            v = None if v is None else v.get(sub)
        if v is None:
            return None
        rows.append(np.asarray(v, dtype=float).reshape(-1))
    if not rows:
        return None
    return np.stack(rows)


def _log_arrays(log: Any) -> dict[str, Any]:
    """Convert a controller log to numpy arrays where possible."""
    if not isinstance(log, Mapping):
        return {}
    out: dict[str, Any] = {}
    for k, v in log.items():
        try:
            out[str(k)] = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            out[str(k)] = v
    return out


def _failure_context(
    uw: Any, episode: Any, info0: Mapping[str, Any], n_act: int, dt: float
) -> dict[str, Any]:
    """What the failure analysis compares against: ``u_max``, the true ``p_s``, ``p_r`` (None: unknown)."""
    params = list(getattr(uw, "nominal_actuator_params", ()) or ())[:n_act]
    u_max = np.array([float(getattr(p, "u_max", np.inf)) for p in params]) if params else None
    p_r = None
    if params and all(hasattr(p, "p_r") for p in params):
        p_r = np.array([float(p.p_r) for p in params])
    plant = episode.get("plant") if isinstance(episode, Mapping) else None
    p_s = plant.get("p_s") if isinstance(plant, Mapping) else None
    fm = info0.get("feasibility_margin")
    try:
        fm = None if fm is None else float(np.min(np.asarray(fm, dtype=float)))
    except (TypeError, ValueError):
        fm = None
    return {"dt": dt, "u_max": u_max, "p_s": None if p_s is None else float(p_s), "p_r": p_r, "fm": fm}


def _analyze(infos: Sequence[Mapping[str, Any]], ctx: Mapping[str, Any], reason: str) -> FailureAnalysis:
    """:func:`ehagym.evaluation.failures.analyze_failure` on the recorded infos of an episode."""
    tr = FailureTrace(
        dt=float(ctx["dt"]),
        u=_collect(infos, "u"),
        x3bar_upper=_collect(infos, "constraints", "x3bar_upper"),
        x3bar_lower=_collect(infos, "constraints", "x3bar_lower"),
        p_a=_collect(infos, "p_a"),
        p_b=_collect(infos, "p_b"),
        cavitation=_collect(infos, "constraints", "cavitation"),
        end_stop=_collect(infos, "constraints", "end_stop"),
    )
    u_max = ctx["u_max"] if ctx["u_max"] is not None else np.full(1, np.inf)
    return analyze_failure(tr, reason, u_max=u_max, p_s=ctx["p_s"], p_r=ctx["p_r"])


def run_episode(task: EpisodeTask) -> EpisodeOutcome:
    """Run one controller on one seed's episode and compute its metrics.

    The episode is drawn with ``reset(seed=task.seed)`` and replayed with
    ``reset(options={"episode": info["episode"]})``. Any exception raised by the controller, a
    non-finite action, or a non-finite plant signal gives a ``failed`` result with the reason;
    errors in building the env itself propagate (they would fail every episode).

    Parameters
    ----------
    task : EpisodeTask
        What to run.

    Returns
    -------
    EpisodeOutcome
        The result, plus the trace and the controller's ``log()`` if ``task.record``.
    """
    t0 = time.perf_counter()
    _import_envs()
    env = make_env(task.env_id, task.env_kwargs)
    run = _Run(task, t0)
    try:
        _, info0 = env.reset(seed=run.seed)
        episode = info0["episode"]
        obs, info0 = env.reset(options={"episode": episode})
        uw = env.unwrapped
        n_act = int(uw.n_actuators)
        run.ctx.update(_failure_context(uw, episode, info0, n_act, float(uw.dt)))
        try:
            ctrl = build_controller(task.entry, env)
            if hasattr(ctrl, "reset"):  # SB3 models and bare predict objects keep no episode state
                ctrl.reset()
        except Exception as err:  # noqa: BLE001 - reported as the episode's failure
            return run.failed(f"controller could not be built: {type(err).__name__}: {err}")
        early = _rollout(env, ctrl, obs, run)
        if early is not None:
            return early
        return _finish(run, env, ctrl, _actuator_v(env, n_act), float(uw.dt))
    finally:
        env.close()


def run_controller(
    env_id: str,
    controller: Any,
    *,
    seed: int = 0,
    env_kwargs: Mapping[str, Any] | None = None,
    config: Mapping[str, Any] | None = None,
    transient: float = DEFAULT_TRANSIENT,
    t_end: float | None = None,
    record: bool = True,
    max_steps: int = 10_000_000,
) -> EpisodeOutcome:
    """One episode of one controller through :func:`run_episode` (the studies' and tests' entry).

    Parameters
    ----------
    env_id : str
        Registered env id.
    controller : str, ControllerEntry or object
        A registry spec (``NAME`` or ``SCHEME:PATH``), an entry, or an object with ``predict``
        (deep-copied for the episode: its ``log()`` comes back in :attr:`EpisodeOutcome.log`).
    seed : int
        Episode seed.
    env_kwargs : mapping, optional
        Env keyword arguments (:func:`ehagym.spec.make_env` checks them).
    config : mapping, optional
        Config overrides of a registry spec.
    transient, t_end : float
        The metric window ``transient <= t <= t_end`` [s] (:mod:`ehagym.evaluation.metrics`).
    record : bool
        Return the trace and the controller's log.
    max_steps : int
        Stop after this many control steps (before the env's time limit).

    Returns
    -------
    EpisodeOutcome
    """
    if isinstance(controller, ControllerEntry):
        entry = controller
    elif isinstance(controller, str):
        entry = ControllerEntry(controller, "spec", controller, dict(config or {}))
    else:
        if config:
            raise ValueError("config overrides go with a registry spec, not with a controller object")
        label = str(getattr(controller, "name", type(controller).__name__))
        entry = ControllerEntry(label, "object", controller)
    task = EpisodeTask(env_id, dict(env_kwargs or {}), entry, int(seed), float(transient), t_end, record,
                       int(max_steps))
    return run_episode(task)


class _Run:
    """What one episode accumulates: the step infos, the failure context, the end of the episode."""

    def __init__(self, task: EpisodeTask, t0: float) -> None:
        self.task, self.t0 = task, t0
        self.label, self.seed = task.entry.label, int(task.seed)
        self.infos: list[Mapping[str, Any]] = []
        self.ctx: dict[str, Any] = {"dt": 0.0, "u_max": None, "p_s": None, "p_r": None, "fm": None}
        self.terminated = False
        self.term_reason: str | None = None

    def analysis(self, reason: str | None, term_reason: str | None) -> FailureAnalysis:
        return _analyze(self.infos, self.ctx, failure_reason(reason, term_reason))

    def failed(self, reason: str, n_steps: int = 0, fm: float | None = None) -> EpisodeOutcome:
        fm = fm if fm is not None else self.ctx["fm"]
        res = EpisodeResult(
            self.label, self.seed, "failed", reason, n_steps, False, fm, fm is None or fm >= 0.0,
            wall_time_s=time.perf_counter() - self.t0, failure=self.analysis(reason, None),
        )
        return EpisodeOutcome(res)


def _rollout(env: Any, ctrl: Any, obs: Any, run: _Run) -> EpisodeOutcome | None:
    """Step ``ctrl`` on ``env`` to the episode's end; a failed outcome if the controller or plant broke."""
    state = None
    episode_start = np.ones((1,), dtype=bool)
    act_shape = env.action_space.shape
    for k in range(run.task.max_steps):
        try:
            action, state = ctrl.predict(obs, state=state, episode_start=episode_start, deterministic=True)
        except Exception as err:  # noqa: BLE001 - reported as the episode's failure
            tb = traceback.format_exception_only(type(err), err)[-1].strip()
            return run.failed(f"controller raised at step {k}: {tb}", k)
        episode_start = np.zeros((1,), dtype=bool)
        a = np.asarray(action, dtype=float).reshape(act_shape)
        if not np.all(np.isfinite(a)):
            return run.failed(f"controller returned a non-finite action {a.tolist()} at step {k}", k)
        a = np.clip(a, -1.0, 1.0).astype(env.action_space.dtype)
        obs, _, term, trunc, info = env.step(a)
        run.infos.append(info)
        if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(np.asarray(info["e"], dtype=float)))):
            return run.failed(f"non-finite plant signal at step {k} (the plant diverged)", k + 1)
        if term or trunc:
            run.terminated = bool(term)
            if run.terminated:
                run.term_reason = str(info.get("termination_reason") or "terminated")
            break
    return None


def _counts(ctrl: Any) -> dict[str, int]:
    """The controller's own event counts (``ctrl.counts()``), if it keeps any."""
    fn = getattr(ctrl, "counts", None)
    return {str(k): int(v) for k, v in fn().items()} if callable(fn) else {}


def _trace(infos: list[Mapping[str, Any]], dt: float, v: np.ndarray) -> EpisodeTrace:
    """The recorded signals of an episode, stacked over its steps."""
    return EpisodeTrace(
        dt=dt,
        e=_collect(infos, "e"),
        x3bar=_collect(infos, "x3bar"),
        u=_collect(infos, "u"),
        v=v,
        z1=_collect(infos, "constraints", "z1"),
        x3bar_upper=_collect(infos, "constraints", "x3bar_upper"),
        x3bar_lower=_collect(infos, "constraints", "x3bar_lower"),
        feasibility_margin=_collect(infos, "feasibility_margin"),
        y=_collect(infos, "y"),
        y_d=_collect(infos, "y_d"),
        cavitation=_collect(infos, "constraints", "cavitation"),
    )


def _finish(run: _Run, env: Any, ctrl: Any, v: np.ndarray, dt: float) -> EpisodeOutcome:
    """Metrics of a finished (truncated or terminated) episode, and its outcome."""
    task, infos, terminated, term_reason = run.task, run.infos, run.terminated, run.term_reason
    trace = _trace(infos, dt, v)
    fm = episode_feasibility_margin(trace)
    status: Literal["ok", "failed"] = "ok"
    reason: str | None = None
    if terminated:
        # a physical failure (end stop, cavitation): the metrics of the part that ran are kept
        # for inspection but, like every failed episode, never aggregated
        status = "failed"
        reason = f"the plant terminated ({term_reason}) at t = {len(infos) * dt:.3f} s"
    try:
        acts: tuple[ActuatorMetrics, ...] = tuple(actuator_metrics(trace, task.transient, task.t_end))
    except ValueError as err:
        acts = ()
        status = "failed"
        reason = (f"{reason}, before the metric window t >= {task.transient} s" if terminated
                  else f"no metrics: {err}")
    bad = [f"{name}[{i}]" for i, a in enumerate(acts) for name in ("e_max", "x3bar_max")
           if not math.isfinite(getattr(a, name))]
    if bad:
        return run.failed(f"non-finite metrics {bad}", len(infos), fm)
    res = EpisodeResult(
        run.label, run.seed, status, reason, len(infos), terminated, fm, fm is None or fm >= 0.0, acts,
        termination_reason=term_reason, wall_time_s=time.perf_counter() - run.t0,
        failure=run.analysis(reason, term_reason) if status == "failed" else None,
        controller_counts=_counts(ctrl),
    )
    log = None
    if task.record:
        log = _log_arrays(ctrl.log()) if callable(getattr(ctrl, "log", None)) else {}
    return EpisodeOutcome(res, trace if task.record else None, log)
