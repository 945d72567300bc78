"""The episode loop, batched: N episodes as one vector env, one ``predict`` per control step.

:func:`run_batch` rolls out a batch of :class:`EpisodeTask` (any mix of plants, seeds and
controllers of one scenario) as one vector env of the task's env (``gymnasium.make_vec``, the
env's ``vector_entry_point``): every episode is drawn with ``reset(seed=task.seed)`` of its own
env settings and replayed in the vector env from its record (``reset(options={"episode": ...})``,
the replay of :func:`ehagym.spec.make_env`'s env, bit for bit), every control step is one
``predict`` call per compiled law for all its envs (the laws' constants and initial state per env,
:meth:`agents.base.MultiActuatorController.concat`, so trials of different gains share a call)
and one call of the step kernel for the envs still running
(:meth:`ehagym.envs.vector.HydraulicVectorEnv.step_arrays`: an episode that ended costs no physics
while the others go on). A controller with ``predict_rows`` (a ``residual:`` or ``sb3:`` policy)
drives all its episodes of the batch with one instance, one call per step (:class:`_RowGroup`);
any other controller without a compiled batch law (a third party's Python law) runs one instance
per episode in the same loop. The signals the metrics,
the failure analysis and the recording need (:data:`PLANES`, 12 doubles per env, actuator and step)
are written into preallocated arrays and reduced by :mod:`ehagym.evaluation.metrics` and
:mod:`ehagym.evaluation.failures` exactly as for one episode, so the number of episodes per batch
changes no number. :func:`run_episode` is a batch of one.

:func:`ehagym.evaluation.runner.evaluate`, ``ehagym reproduce`` and the tuning studies
(:mod:`ehagym.evaluation.tuning`) group their tasks with :func:`make_batches`
(:mod:`ehagym.evaluation.batches`, which also keeps each process's envs and drawn records between
batches) and run the batches on one persistent pool (:mod:`ehagym.evaluation.executors`). A batch
is a picklable list of tasks (:mod:`ehagym.evaluation.outcome`), so it runs the same in this
process, in a worker process or on Ray.
"""

from __future__ import annotations

import copy
import math
import time
import traceback
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np

from ehagym.envs.registration import available_envs, make_env
from ehagym.envs.registration import register_envs as _import_envs
from ehagym.evaluation.batches import (
    MAX_BATCH_BYTES,
    PLANES,
    _Cache,
    _canonical,
    _is_vector_env,
    _n_steps_hint,
    batch_key,
    make_batches,
)
from ehagym.evaluation.controllers import ControllerEntry, build_controller
from ehagym.evaluation.failures import FailureAnalysis, FailureTrace, analyze_failure, failure_reason
from ehagym.evaluation.metrics import (
    DEFAULT_TRANSIENT,
    ActuatorMetrics,
    EpisodeTrace,
    actuator_metrics,
    episode_feasibility_margin,
)
from ehagym.evaluation.outcome import EpisodeOutcome, EpisodeResult, EpisodeTask

__all__ = [
    "MAX_BATCH_BYTES",
    "PLANES",
    "EpisodeOutcome",
    "EpisodeResult",
    "EpisodeTask",
    "available_envs",
    "batch_key",
    "make_batches",
    "make_env",
    "run_batch",
    "run_controller",
    "run_episode",
]


def _actuator_v(env: Any, n_act: int) -> np.ndarray:
    """Area ratio ``A_b / A_a`` of each actuator from the env's nominal parameters."""
    params = getattr(env.unwrapped, "nominal_actuator_params", None)
    if params is None:
        raise AttributeError("env.unwrapped must expose nominal_actuator_params (see docs/design.md)")
    return np.array([float(p.A_b / p.A_a) for p in params][:n_act])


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


def _counts(ctrl: Any) -> dict[str, int]:
    """The controller's own event counts (``ctrl.counts()``), if it keeps any."""
    fn = getattr(ctrl, "counts", None)
    return {str(k): int(v) for k, v in fn().items()} if callable(fn) else {}


# ---- the batched loop ---------------------------------------------------------------------------

def _is_batch_law(ctrl: Any) -> bool:
    """A compiled law that runs many envs in one call (:class:`agents.base.MultiActuatorController`)."""
    return callable(getattr(ctrl, "act_rows", None)) and callable(getattr(type(ctrl), "concat", None))


def _entry_key(entry: ControllerEntry) -> str:
    spec = entry.spec if entry.kind == "spec" else f"object:{id(entry.spec)}"
    return _canonical([entry.label, entry.kind, spec, entry.config])


class _Episode:
    """One env of a batch: its task, what it has recorded, and how it ended."""

    def __init__(self, b: int, task: EpisodeTask, record: Mapping[str, Any]) -> None:
        self.b, self.task = b, task
        self.label, self.seed = task.entry.label, int(task.seed)
        self.record = record
        self.n = 0  # steps recorded
        self.ctx: dict[str, Any] = {"dt": 0.0, "u_max": None, "p_s": None, "p_r": None, "fm": None}
        self.terminated = False
        self.term_reason: str | None = None
        self.failed_reason: str | None = None
        self.failed_steps = 0
        self.ctrl: Any = None  # the controller of this episode alone (not a batch law)
        self.group: _RowGroup | None = None  # or the batched Python law it shares
        self.local = 0
        self.state: Any = None
        self.build_error: str | None = None


class _Batch:
    """The recording buffers of a batch and the reduction of one env's rows to its outcome.

    ``buf (n_steps, len(PLANES), n_envs, n_act)``, the envs of a step packed in its first columns:
    from step ``k0`` of a segment on, column ``c`` holds the ``c``-th env still running
    (:meth:`columns`), so a step writes its rows as slices, whichever envs have ended. A plane an
    env does not report (an env of another package) is marked missing and reads as absent, as it
    would from its info dicts.
    """

    def __init__(self, n_steps: int, n_envs: int, n_act: int, dt: float, v: np.ndarray) -> None:
        self.buf = np.empty((n_steps, len(PLANES), n_envs, n_act))
        self.dt, self.v = dt, v
        self.missing = np.zeros((n_envs, len(PLANES)), dtype=bool)
        self.fm: Any = None  # feasibility margin rows of an env: (n_envs,) constant, or lists per step
        self.sig: dict[int, np.ndarray] = {}  # recorded law signals (n_steps, n_act, n_sig) per env
        self.u_max: np.ndarray | None = None  # nominal valve voltage limit per actuator [V]
        self._segs: list[tuple[int, np.ndarray]] = []  # (first step, column of each env or -1)
        self._idx: np.ndarray | None = None

    def columns(self, k: int, idx: np.ndarray) -> None:
        """From step ``k`` on, column ``c`` holds env ``idx[c]`` (nothing to do for the same ``idx``)."""
        if idx is self._idx:
            return
        col = np.full(self.missing.shape[0], -1, dtype=np.intp)
        col[idx] = np.arange(len(idx))
        if self._segs and self._segs[-1][0] == k:
            self._segs[-1] = (k, col)
        else:
            self._segs.append((k, col))
        self._idx = idx

    def ensure(self, k: int) -> None:
        """Room for step ``k`` (the buffers double when an episode runs longer than announced)."""
        if k < self.buf.shape[0]:
            return
        grow = self.buf.shape[0]
        self.buf = np.concatenate([self.buf, np.empty_like(self.buf[:grow])])
        for b, arr in self.sig.items():
            self.sig[b] = np.concatenate([arr, np.empty_like(arr[:grow])])

    def series(self, ep: _Episode, name: str, n: int | None = None) -> np.ndarray | None:
        """Plane ``name`` of the env's first ``n`` steps (its ``ep.n``), ``(n, n_act)``."""
        n = ep.n if n is None else n
        i = PLANES.index(name)
        if n == 0 or self.missing[ep.b, i]:
            return None
        parts = []
        for s, (k0, col) in enumerate(self._segs):
            if k0 >= n:
                break
            k1 = min(n, self._segs[s + 1][0]) if s + 1 < len(self._segs) else n
            parts.append(self.buf[k0:k1, i, col[ep.b], :])
        return np.ascontiguousarray(parts[0]) if len(parts) == 1 else np.concatenate(parts)

    def failure_trace(self, ep: _Episode, n: int | None = None) -> FailureTrace:
        s = self.series
        return FailureTrace(dt=self.dt, u=s(ep, "u", n), x3bar_upper=s(ep, "x3bar_upper", n),
                            x3bar_lower=s(ep, "x3bar_lower", n), p_a=s(ep, "p_a", n), p_b=s(ep, "p_b", n),
                            cavitation=s(ep, "cavitation", n), end_stop=s(ep, "end_stop", n))

    def fm_series(self, ep: _Episode) -> np.ndarray | None:
        if ep.n == 0:
            return None
        if isinstance(self.fm, np.ndarray):
            return np.full((ep.n, 1), self.fm[ep.b])
        rows = self.fm[ep.b][:ep.n]
        return None if any(r is None for r in rows) else np.stack(rows)

    def trace(self, ep: _Episode) -> EpisodeTrace:
        s = self.series
        return EpisodeTrace(
            dt=self.dt, e=s(ep, "e"), x3bar=s(ep, "x3bar"), u=s(ep, "u"), v=self.v, z1=s(ep, "z1"),
            x3bar_upper=s(ep, "x3bar_upper"), x3bar_lower=s(ep, "x3bar_lower"),
            feasibility_margin=self.fm_series(ep), y=s(ep, "y"), y_d=s(ep, "y_d"),
            cavitation=s(ep, "cavitation"), u_max=self.u_max,
        )


class _VectorSim:
    """The batch as one of ehagym's vector envs (the fast path: one step kernel call per step)."""

    def __init__(self, tasks: Sequence[EpisodeTask], records: Sequence[Mapping[str, Any]]) -> None:
        n = len(tasks)
        self.venv = venv = _Cache.vector_env(tasks[0], n)
        self.obs, info0 = venv.reset(options={"episode": [copy.deepcopy(r) for r in records]})
        self.n_act = int(venv.n_actuators)
        self.dt = float(venv.dt)
        self.nominal = list(venv.nominal_actuator_params)[:self.n_act]
        self.v = _actuator_v(venv, self.n_act)
        self.act_shape = venv.single_action_space.shape
        fm = np.asarray(info0["feasibility_margin"], dtype=float).reshape(n, -1)
        self.fm0: list[float | None] = [float(np.min(r)) for r in fm]
        self.n = n

    def start(self, batch: _Batch) -> None:
        batch.fm = np.array(self.fm0, dtype=float)

    def step(self, actions: np.ndarray, idx: np.ndarray, batch: _Batch, k: int) -> tuple[Any, ...]:
        """Step the envs ``idx``, their signals into row ``k``; ``(finite, term, trunc, reason)``."""
        m = len(idx)
        full = m == self.n
        a = (actions if full else actions[idx]).astype(np.float64)
        o, vals, flags, ref = self.venv.step_arrays(a, idx)
        row = batch.buf[k]  # env idx[r] in column r (:meth:`_Batch.columns`)
        row[0:8, :m] = vals[8:16]
        row[8, :m] = vals[0]
        row[9:11, :m] = vals[2:4]
        row[11, :m] = ref[:, 0]
        if full:
            self.obs = o
        else:
            self.obs = self.obs.copy()
            self.obs[idx] = o
        finite = np.isfinite(o).all(axis=1) & np.isfinite(vals[2]).all(axis=1)

        def reason(r: int) -> str:
            return "non_finite" if flags[0, r] else "end_stop" if flags[1, r] else "cavitation"

        return finite, flags[3], flags[4], reason


#: Where each plane of the buffer is in an env's step info (``(key, sub-key)``).
_INFO_PLACES = (("constraints", "z1"), ("constraints", "x3bar_upper"), ("constraints", "x3bar_lower"),
                ("u", None), ("p_a", None), ("p_b", None), ("constraints", "cavitation"),
                ("constraints", "end_stop"), ("y", None), ("e", None), ("x3bar", None), ("y_d", None))


class _EnvsSim:
    """The batch as single envs stepped one by one (an env of another package obeying the env contract).

    Each episode gets its own env (``make_env``), drawn with ``reset(seed=...)`` and replayed from
    its record; the signals are read from the step infos (a signal the env does not report is
    absent, as in its info).
    """

    def __init__(self, tasks: Sequence[EpisodeTask]) -> None:
        self.envs = []
        self.obs_rows = []
        self.records: list[Any] = []
        fms: list[float | None] = []
        for t in tasks:
            env = make_env(t.env_id, t.env_kwargs)
            _, info = env.reset(seed=int(t.seed))
            rec = info["episode"]
            self.records.append(rec)
            o, info = env.reset(options={"episode": rec})
            self.envs.append(env)
            self.obs_rows.append(o)
            fm = info.get("feasibility_margin")
            try:
                fms.append(None if fm is None else float(np.min(np.asarray(fm, dtype=float))))
            except (TypeError, ValueError):
                fms.append(None)
        self.fm0 = fms
        uw = self.envs[0].unwrapped
        self.n_act = int(uw.n_actuators)
        self.dt = float(uw.dt)
        self.nominal = list(getattr(uw, "nominal_actuator_params", ()) or ())[:self.n_act]
        self.v = _actuator_v(self.envs[0], self.n_act)
        self.act_shape = self.envs[0].action_space.shape
        self.dtype = self.envs[0].action_space.dtype
        self.obs = np.stack([np.asarray(o) for o in self.obs_rows])
        self.reasons: dict[int, str] = {}

    def start(self, batch: _Batch) -> None:
        batch.fm = [[] for _ in self.envs]

    def step(self, actions: np.ndarray, idx: np.ndarray, batch: _Batch, k: int) -> tuple[Any, ...]:
        finite = np.ones(len(idx), dtype=bool)
        term = np.zeros(len(idx), dtype=bool)
        trunc = np.zeros(len(idx), dtype=bool)
        for r, b in enumerate(idx):
            o, _, te, tr, info = self.envs[b].step(actions[b].astype(self.dtype))
            self.obs[b] = o
            for i, (key, sub) in enumerate(_INFO_PLACES):
                val = info.get(key)
                if sub is not None:
                    val = None if val is None else val.get(sub)
                if val is None:
                    batch.missing[b, i] = True
                else:
                    batch.buf[k, i, r] = np.asarray(val, dtype=float).reshape(-1)
            fm = info.get("feasibility_margin")
            batch.fm[b].append(None if fm is None else np.asarray(fm, dtype=float).reshape(-1))
            e = np.asarray(info["e"], dtype=float)
            finite[r] = bool(np.all(np.isfinite(o)) and np.all(np.isfinite(e)))
            term[r], tr_ = bool(te), bool(tr)
            trunc[r] = tr_
            if te:
                self.reasons[int(b)] = str(info.get("termination_reason") or "terminated")
        rows = list(idx)

        def reason(r: int) -> str:
            return self.reasons[int(rows[r])]

        return finite, term, trunc, reason

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _analysis(batch: _Batch, ep: _Episode, reason: str | None, term_reason: str | None,
              n: int | None = None) -> FailureAnalysis:
    ctx = ep.ctx
    u_max = ctx["u_max"] if ctx["u_max"] is not None else np.full(1, np.inf)
    return analyze_failure(batch.failure_trace(ep, n), failure_reason(reason, term_reason), u_max=u_max,
                           p_s=ctx["p_s"], p_r=ctx["p_r"])


def _failed(batch: _Batch, ep: _Episode, reason: str, n_steps: int, wall: float,
            fm: float | None = None) -> EpisodeOutcome:
    fm = fm if fm is not None else ep.ctx["fm"]
    res = EpisodeResult(ep.label, ep.seed, "failed", reason, n_steps, False, fm, fm is None or fm >= 0.0,
                        wall_time_s=wall, failure=_analysis(batch, ep, reason, None, n_steps))
    return EpisodeOutcome(res)


def _finish(batch: _Batch, ep: _Episode, log: dict[str, Any] | None, wall: float) -> EpisodeOutcome:
    """Metrics of a finished (truncated or terminated) episode, and its outcome."""
    task = ep.task
    if ep.failed_reason is not None:
        return _failed(batch, ep, ep.failed_reason, ep.failed_steps, wall)
    trace = batch.trace(ep)
    fm = episode_feasibility_margin(trace)
    status: Literal["ok", "failed"] = "ok"
    reason: str | None = None
    if ep.terminated:
        # a physical failure (end stop, cavitation): the metrics of the part that ran are kept
        # for inspection but, like every failed episode, never aggregated
        status = "failed"
        reason = f"the plant terminated ({ep.term_reason}) at t = {ep.n * batch.dt:.3f} s"
    try:
        acts: tuple[ActuatorMetrics, ...] = tuple(actuator_metrics(trace, task.transient, task.t_end))
    except ValueError as err:
        acts = ()
        status = "failed"
        reason = (f"{reason}, before the metric window t >= {task.transient} s" if ep.terminated
                  else f"no metrics: {err}")
    bad = [f"{name}[{i}]" for i, a in enumerate(acts) for name in ("e_max", "x3bar_max")
           if not math.isfinite(getattr(a, name))]
    if bad:
        return _failed(batch, ep, f"non-finite metrics {bad}", ep.n, wall, fm)
    res = EpisodeResult(
        ep.label, ep.seed, status, reason, ep.n, ep.terminated, fm, fm is None or fm >= 0.0, acts,
        termination_reason=ep.term_reason, wall_time_s=wall,
        failure=_analysis(batch, ep, reason, ep.term_reason) if status == "failed" else None,
        controller_counts=(_counts(ep.ctrl) if ep.ctrl is not None else
                           {str(k): int(v) for k, v in ep.group.per_episode(ep, "counts").items()}
                           if ep.group is not None else {}),
    )
    return EpisodeOutcome(res, trace if task.record else None, log if task.record else None)


class _LawGroup:
    """Envs of a batch driven by one compiled law: one kernel call per step for all of them."""

    def __init__(self, law: Any, rows: np.ndarray, n_act: int) -> None:
        self.law = law
        self.rows = rows  # batch env of each law env
        self.n_act = n_act
        self.n_sig = len(law.signals)
        self._idx: np.ndarray | None = None
        self._sel: tuple[np.ndarray, ...] = ()

    def _select(self, idx: np.ndarray, running: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(rows, local, out, sig)`` of the running envs, rebuilt when they change (a new ``idx``)."""
        if idx is not self._idx:
            keep = running[self.rows]
            local = np.flatnonzero(keep) if not keep.all() else np.arange(len(keep))
            local = local.astype(np.int64)
            k = len(local)
            self._sel = (self.rows[local], local, np.empty((k, self.n_act), dtype=np.float32),
                         np.empty((k, self.n_act, self.n_sig)))
            self._idx = idx
        return self._sel

    def act(self, idx: np.ndarray, running: np.ndarray, obs: np.ndarray, start: bool,
            actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the law of the running envs; their actions into ``actions``; ``(rows, local, sig)``.

        ``idx`` are the batch envs running at the start of the step (``running``'s ones): the
        selection of this law's envs is kept while it is the same array.
        """
        rows, local, out, sig = self._select(idx, running)
        starts = np.full(len(local), start, dtype=np.bool_)
        self.law.act_rows(np.ascontiguousarray(obs[rows]), local, starts, out, sig)
        actions[rows] = out
        return rows, local, sig


class _RowGroup:
    """Episodes of a batch driven by one controller with ``predict_rows`` (a batched Python law).

    The controller keeps a state per row (env ``i`` of its rows is ``envs == i``):
    ``predict_rows(observation (k, n_obs), envs (k,) int64, episode_start (k,) bool) -> actions
    (k, n_act)``; optionally ``counts(env=i)`` and ``log(env=i)`` per episode. It must give every
    row the numbers its own instance would give that episode alone.
    """

    def __init__(self, ctrl: Any, members: Sequence[_Episode]) -> None:
        self.ctrl = ctrl
        self.rows = np.array([ep.b for ep in members], dtype=np.int64)
        for i, ep in enumerate(members):
            ep.group, ep.local = self, i

    def act(self, running: np.ndarray, obs: np.ndarray, start: bool, actions: np.ndarray,
            eps: Sequence[_Episode], k: int, act_shape: tuple[int, ...]) -> None:
        local = np.flatnonzero(running[self.rows]).astype(np.int64)
        if not len(local):
            return
        rows = self.rows[local]
        try:
            a = self.ctrl.predict_rows(np.ascontiguousarray(obs[rows]), local,
                                       episode_start=np.full(len(local), start, dtype=bool))
        except Exception as err:  # noqa: BLE001 - reported as the episodes' failure
            tb = traceback.format_exception_only(type(err), err)[-1].strip()
            for b in rows:
                eps[b].failed_reason, eps[b].failed_steps = f"controller raised at step {k}: {tb}", k
                running[b] = False
            return
        a = np.asarray(a, dtype=float).reshape((len(local),) + act_shape)
        for r, b in enumerate(rows):
            if not np.all(np.isfinite(a[r])):
                eps[b].failed_reason = f"controller returned a non-finite action {a[r].tolist()} at step {k}"
                eps[b].failed_steps = k
                running[b] = False
            else:
                actions[b] = np.clip(a[r], -1.0, 1.0).astype(np.float32)

    def per_episode(self, ep: _Episode, what: str) -> Any:
        fn = getattr(self.ctrl, what, None)
        if not callable(fn):
            return {}
        try:
            return fn(env=ep.local)
        except TypeError:
            return {}


def run_batch(tasks: Sequence[EpisodeTask]) -> list[EpisodeOutcome]:
    """Run a batch of episodes of one scenario (:func:`batch_key`) and compute their metrics.

    Each episode gives the numbers it gives alone: drawn with ``reset(seed=task.seed)`` in its own
    env settings, replayed from its record, its controller built for its env (a compiled law
    shares one kernel call with the other envs of its law, with its own constants and state). A
    controller that raises or returns a non-finite action, or a plant signal that turns
    non-finite, fails that episode (with the reason) and the others go on; errors in building the
    env itself propagate (they would fail every episode).

    Parameters
    ----------
    tasks : sequence of EpisodeTask
        The batch (one scenario; at least one task).

    Returns
    -------
    list of EpisodeOutcome
        In the order of ``tasks``; the trace and the controller's log where ``task.record``.

    Raises
    ------
    ValueError
        If the tasks are not of one scenario.
    """
    t0 = time.perf_counter()
    tasks = list(tasks)
    if not tasks:
        return []
    _import_envs()
    keys = {batch_key(t) for t in tasks}
    if len(keys) != 1:
        raise ValueError(f"a batch holds the episodes of one scenario; got {len(keys)} (use make_batches)")
    fast = _is_vector_env(tasks[0])
    eps = [_Episode(b, t, _Cache.record(t) if fast else None) for b, t in enumerate(tasks)]
    sim: Any = _VectorSim(tasks, [ep.record for ep in eps]) if fast else _EnvsSim(tasks)
    if not fast:
        for ep, rec in zip(eps, sim.records, strict=True):
            ep.record = rec
    try:
        return _rollout(sim, eps, t0)
    finally:
        if not fast:
            sim.close()


def _rollout(sim: Any, eps: Sequence[_Episode], t0: float) -> list[EpisodeOutcome]:
    """Step every episode of ``sim`` to its end: one predict per law and step, one physics call per step."""
    n = len(eps)
    na, dt = sim.n_act, sim.dt
    u_max = np.array([float(getattr(p, "u_max", np.inf)) for p in sim.nominal]) if sim.nominal else None
    p_r = (np.array([float(p.p_r) for p in sim.nominal])
           if sim.nominal and all(hasattr(p, "p_r") for p in sim.nominal) else None)
    limits = np.array([int(ep.task.max_steps) for ep in eps], dtype=np.int64)
    batch = _Batch(max(_n_steps_hint(ep.task) for ep in eps), n, na, dt, sim.v)
    batch.u_max = u_max
    sim.start(batch)
    for ep in eps:
        plant = ep.record.get("plant") if isinstance(ep.record, Mapping) else None
        p_s = plant.get("p_s") if isinstance(plant, Mapping) else None
        ep.ctx.update(dt=dt, u_max=u_max, p_s=None if p_s is None else float(p_s), p_r=p_r, fm=sim.fm0[ep.b])
    groups, singles, running = _start_controllers(eps, batch, na)
    act_shape = sim.act_shape
    actions = np.zeros((n, na), dtype=np.float32)
    idx = np.flatnonzero(running).astype(np.int64)
    k = 0
    while len(idx):
        batch.ensure(k)
        _predict(groups, singles, eps, sim.obs, k, idx, running, actions, batch, act_shape)
        if not running[idx].all():  # a controller failed an episode
            idx = np.flatnonzero(running).astype(np.int64)
            if len(idx) == 0:
                break
        # ---- one physics step for the episodes still running (the same idx array while none ends)
        batch.columns(k, idx)
        finite, term, trunc, reason = sim.step(actions, idx, batch, k)
        ended = ~finite | term | trunc | (k + 1 >= limits[idx])
        for r in np.flatnonzero(ended):
            ep = eps[int(idx[r])]
            ep.n = k + 1
            running[ep.b] = False
            if not finite[r]:
                ep.failed_reason = f"non-finite plant signal at step {k} (the plant diverged)"
                ep.failed_steps = k + 1
            elif term[r]:
                ep.terminated = True
                ep.term_reason = reason(int(r))
        if ended.any():
            idx = np.flatnonzero(running).astype(np.int64)
        k += 1
    wall = (time.perf_counter() - t0) / n
    return [_finish(batch, ep, _batch_log(batch, ep, groups) if ep.task.record else None, wall) for ep in eps]


def _start_controllers(eps: Sequence[_Episode], batch: _Batch,
                       na: int) -> tuple[list[Any], list[_Episode], np.ndarray]:
    """Build the controllers (:func:`_build_controllers`); ``(groups, single episodes, running mask)``."""
    groups: list[Any] = list(_build_controllers(eps))
    running = np.ones(len(eps), dtype=bool)
    for ep in eps:
        if ep.build_error is not None:
            ep.failed_reason, ep.failed_steps = ep.build_error, 0
            running[ep.b] = False
    singles = [ep for ep in eps if ep.ctrl is not None and running[ep.b]]
    laws = list(groups)
    groups += list({id(ep.group): ep.group for ep in eps if ep.group is not None}.values())
    for g in laws:
        for b in g.rows:
            if eps[b].task.record:
                batch.sig[int(b)] = np.empty((batch.buf.shape[0], na, g.n_sig))
    return groups, singles, running


def _predict(groups: Sequence[_LawGroup], singles: Sequence[_Episode], eps: Sequence[_Episode],
             obs: np.ndarray, k: int, idx: np.ndarray, running: np.ndarray, actions: np.ndarray,
             batch: _Batch, act_shape: tuple[int, ...]) -> None:
    """Step ``k``'s actions of the running episodes ``idx`` into ``actions`` (a broken controller fails one).

    One kernel call per compiled law for all its envs, one ``predict`` per episode of the others
    (as an episode alone: its action checked finite, clipped to [-1, 1], cast to float32).
    """
    start = k == 0
    for g in groups:
        if isinstance(g, _RowGroup):
            g.act(running, obs, start, actions, eps, k, act_shape)
            continue
        rows, _, sig = g.act(idx, running, obs, start, actions)
        if batch.sig:
            for r, b in enumerate(rows):
                if int(b) in batch.sig:
                    batch.sig[int(b)][k] = sig[r]
    for ep in singles:
        if not running[ep.b]:
            continue
        try:
            a, ep.state = ep.ctrl.predict(obs[ep.b], state=ep.state,
                                          episode_start=np.full((1,), start, dtype=bool), deterministic=True)
        except Exception as err:  # noqa: BLE001 - reported as the episode's failure
            tb = traceback.format_exception_only(type(err), err)[-1].strip()
            ep.failed_reason, ep.failed_steps = f"controller raised at step {k}: {tb}", k
            running[ep.b] = False
            continue
        a = np.asarray(a, dtype=float).reshape(act_shape)
        if not np.all(np.isfinite(a)):
            ep.failed_reason = f"controller returned a non-finite action {a.tolist()} at step {k}"
            ep.failed_steps = k
            running[ep.b] = False
            continue
        actions[ep.b] = np.clip(a, -1.0, 1.0).astype(np.float32)
    # a law's non-finite action fails its episode (actions of ended envs are finite or already failed)
    if any(isinstance(g, _LawGroup) for g in groups) and not np.isfinite(actions).all():
        bad = ~np.isfinite(actions[idx]).all(axis=1) & running[idx]
        for b in idx[bad]:
            ep = eps[b]
            a = actions[b].astype(float).tolist()
            ep.failed_reason = f"controller returned a non-finite action {a} at step {k}"
            ep.failed_steps = k
            running[b] = False


def _batch_log(batch: _Batch, ep: _Episode, groups: Sequence[_LawGroup]) -> dict[str, Any]:
    """The controller's ``log()`` of one episode: its own (single controller) or the recorded law signals."""
    if ep.ctrl is not None:
        return _log_arrays(ep.ctrl.log()) if callable(getattr(ep.ctrl, "log", None)) else {}
    if ep.group is not None:
        return _log_arrays(ep.group.per_episode(ep, "log"))
    for g in groups:
        if not isinstance(g, _LawGroup):
            continue
        if ep.b in g.rows and ep.b in batch.sig:
            arr = batch.sig[ep.b][:ep.n] * g.law.signal_units
            return _log_arrays({name: arr[:, :, i] for i, name in enumerate(g.law.signals)})
    return {}


def _build_controllers(eps: Sequence[_Episode]) -> list[_LawGroup]:
    """Build each episode's controller, one build per controller of the batch.

    A compiled law's envs become one :class:`_LawGroup` per kernel, a controller with
    ``predict_rows`` one :class:`_RowGroup`, any other controller one instance per episode.
    """
    built: dict[str, Any] = {}
    laws: dict[Any, list[tuple[Any, _Episode]]] = {}
    rowed: dict[str, list[_Episode]] = {}
    for ep in eps:
        task = ep.task
        key = _entry_key(task.entry)  # a controller reads the nominal plant: one build per batch
        if key not in built:
            try:
                env = _Cache.env(task.env_id, task.env_kwargs)
                built[key] = build_controller(task.entry, env)
            except Exception as err:  # noqa: BLE001 - reported as the episode's failure
                built[key] = err
        ctrl = built[key]
        if isinstance(ctrl, Exception):
            ep.build_error = f"controller could not be built: {type(ctrl).__name__}: {ctrl}"
            continue
        if _is_batch_law(ctrl) and task.entry.kind == "spec":
            laws.setdefault((type(ctrl), ctrl.kernel), []).append((ctrl, ep))
        elif callable(getattr(ctrl, "predict_rows", None)) and task.entry.kind == "spec":
            rowed.setdefault(key, []).append(ep)
        else:
            mine = copy.deepcopy(ctrl)  # state of its own, like an episode alone
            try:
                if hasattr(mine, "reset"):  # SB3 models and bare predict objects keep no episode state
                    mine.reset()
            except Exception as err:  # noqa: BLE001 - reported as the episode's failure
                ep.build_error = f"controller could not be built: {type(err).__name__}: {err}"
                continue
            ep.ctrl = mine
    groups = []
    for members in laws.values():
        ctrls = [c for c, _ in members]
        law = type(ctrls[0]).concat(ctrls, [1] * len(ctrls))
        rows = np.array([ep.b for _, ep in members], dtype=np.int64)
        groups.append(_LawGroup(law, rows, ctrls[0].n_actuators))
    for key, members in rowed.items():
        mine = copy.deepcopy(built[key])
        try:
            if hasattr(mine, "reset"):
                mine.reset()
        except Exception as err:  # noqa: BLE001 - reported as the episodes' failure
            for ep in members:
                ep.build_error = f"controller could not be built: {type(err).__name__}: {err}"
            continue
        _RowGroup(mine, members)
    return groups


def run_episode(task: EpisodeTask) -> EpisodeOutcome:
    """Run one controller on one seed's episode and compute its metrics: a batch of one (:func:`run_batch`).

    Parameters
    ----------
    task : EpisodeTask
        What to run.

    Returns
    -------
    EpisodeOutcome
        The result, plus the trace and the controller's ``log()`` if ``task.record``.
    """
    return run_batch([task])[0]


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


