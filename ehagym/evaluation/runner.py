"""Fair, reproducible evaluation of controllers on randomized episodes.

:func:`evaluate` runs every controller on exactly the same episodes: for each seed ``s`` the
environment draws its plant, payload, load, reference and sensor seed with ``reset(seed=s)``, and
each controller then runs on that draw replayed with ``reset(options={"episode": info["episode"]})``.
A unit of work is one (controller, seed) pair; it builds its own environment and controller, so
its result depends only on the pair and not on which process runs it, in which order, or with
how many workers. On one machine the results are therefore identical bit for bit with
``workers=1`` (in this process), ``workers=N`` (local processes, ``spawn`` start method) and
``backend="ray"`` (tested). Across machines, numpy's elementwise float64 operations are IEEE
exact, but vectorized libm calls (``exp``, ``sqrt`` via SIMD paths) and numba-compiled kernels may
differ in the last bits between CPUs, and the error-controlled sub-stepping (rtol 1e-6) can turn
such a difference into a different step size: expect metric agreement to about the integrator
tolerance (1e-6 relative) for tracking controllers, and larger differences where a controller
switches bang-bang.

Controllers may be given as

* a name known to :func:`agents.make_controller` (``"pi"``, ``"qlf_dob"``, ...);
* a path to a stable-baselines3 model zip (``"models/sac.zip"``, optionally ``"sac:models/x.zip"``
  to name the algorithm); SB3 is imported only when such a controller is evaluated;
* ``"prefix:PATH"`` for a prefix of :data:`CONTROLLER_PREFIXES` (``"residual:models/x"``: a residual
  RL policy on its analytic base controller, :mod:`agents.residual.controller`); the loader is
  imported only when such a controller is evaluated;
* any object with ``predict(obs, state, episode_start, deterministic) -> (action, state)``
  (deep-copied for every episode; it must be picklable to run in worker processes or on Ray).

An episode whose controller raises, returns a non-finite action, drives the plant to a
non-finite state, or makes the env terminate it (end stop, cavitation) is marked ``failed`` with
the reason, and the run goes on; failed episodes are never aggregated, and infeasible ones
(negative feasibility margin) are aggregated apart. Each failed episode carries a
:class:`~ehagym.evaluation.failures.FailureAnalysis` (when, which actuator, why, and what saturated
first before it), listed with the failure clusters in ``summary.md``. With ``out=DIR`` each
finished episode is written atomically (temporary file + :func:`os.replace`) to
``DIR/episodes/<controller>/seed_<s>.json``; ``resume=True`` reuses those files (when they were
produced by the same configuration) and recomputes only the missing episodes.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import importlib
import inspect
import io
import json
import math
import multiprocessing
import os
import shutil
import time
import traceback
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ehagym.evaluation.failures import FailureAnalysis, FailureTrace, analyze_failure, failure_reason
from ehagym.evaluation.metrics import (
    DEFAULT_TRANSIENT,
    EPISODE_METRICS,
    METRICS,
    TABLE_METRICS,
    VIOLATION_METRICS,
    ActuatorMetrics,
    EpisodeTrace,
    GroupSummary,
    actuator_metrics,
    actuator_names,
    check_metric_names,
    episode_feasibility_margin,
    summarize_group,
)

__all__ = [
    "EPISODE_METRICS",
    "ControllerEntry",
    "ControllerSummary",
    "EpisodeOutcome",
    "EpisodeResult",
    "EpisodeTask",
    "EvaluationResult",
    "atomic_write_text",
    "build_controller",
    "available_controllers",
    "available_envs",
    "evaluate",
    "load_sb3_model",
    "make_env",
    "resolve_controllers",
    "run_episode",
]

#: The names documented in the controller contract (used if ``agents`` does not list its own).
DOCUMENTED_CONTROLLERS = ("pi", "qlf_dob", "qlf_dob_matched", "blf_dsc", "blf_dsc_paper")
SB3_ALGOS = ("A2C", "DDPG", "PPO", "SAC", "TD3")
#: ``prefix -> "module:loader"``; ``loader(path, env)`` builds the controller of ``"prefix:path"``.
CONTROLLER_PREFIXES: dict[str, str] = {
    "residual": "agents.residual.controller:load_residual_controller",
}
FORMAT_VERSION = 2

Backend = Literal["local", "ray"]


# ---- environments -------------------------------------------------------------------------------


def _import_envs() -> None:
    """Register the package's environments (``import ehagym`` registers them)."""
    importlib.import_module("ehagym")
    try:
        importlib.import_module("ehagym.envs")
    except ImportError:  # pragma: no cover - envs package missing only in a broken install
        pass


def available_envs() -> list[str]:
    """Return the registered Gymnasium ids of this package (``ehagym/...``)."""
    import gymnasium as gym

    _import_envs()
    return sorted(k for k in gym.registry if k.startswith("ehagym/"))


def _check_env_id(env_id: str) -> None:
    """Raise a :class:`ValueError` listing the valid ids if ``env_id`` is not registered."""
    import gymnasium as gym

    _import_envs()
    name = env_id
    if ":" in env_id:
        mod, name = env_id.split(":", 1)
        try:
            importlib.import_module(mod)
        except ImportError as err:
            raise ValueError(f"env id {env_id!r}: cannot import module {mod!r} ({err})") from None
    if name not in gym.registry:
        raise ValueError(f"unknown env id {env_id!r}; valid ids are {available_envs()}")


def env_kwarg_names(env_id: str) -> list[str] | None:
    """Keyword arguments accepted by the env's constructor (``None`` if it takes ``**kwargs``)."""
    import gymnasium as gym

    _check_env_id(env_id)
    spec = gym.spec(env_id.split(":", 1)[-1])
    ep = spec.entry_point
    if isinstance(ep, str):
        mod, attr = ep.split(":")
        ep = getattr(importlib.import_module(mod), attr)
    sig = inspect.signature(ep)
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values()):
        return None
    names = [n for n, p in sig.parameters.items() if p.kind is not inspect.Parameter.VAR_POSITIONAL]
    return [n for n in names if n != "self"] + ["max_episode_steps"]


def make_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> Any:
    """``gymnasium.make(env_id, **env_kwargs)`` with clear errors for bad ids and keys.

    Raises
    ------
    ValueError
        On an unknown env id or keyword (the valid choices are listed).
    """
    import gymnasium as gym

    _check_env_id(env_id)
    kwargs = dict(env_kwargs or {})
    valid = env_kwarg_names(env_id)
    if valid is not None:
        bad = sorted(set(kwargs) - set(valid))
        if bad:
            raise ValueError(f"unknown env option(s) {bad} for {env_id}; valid options are {sorted(valid)}")
    return gym.make(env_id, **kwargs)


# ---- controllers --------------------------------------------------------------------------------


def available_controllers() -> list[str]:
    """Return the names accepted by :func:`agents.make_controller`."""
    for modname in ("agents", "agents.base"):
        try:
            mod = importlib.import_module(modname)
        except ImportError:
            continue
        names = getattr(mod, "CONTROLLERS", None)
        if names is None and callable(getattr(mod, "controller_names", None)):
            names = mod.controller_names()
        if names is not None:
            return list(names)
    return list(DOCUMENTED_CONTROLLERS)


@dataclass(frozen=True)
class ControllerEntry:
    """One controller to evaluate.

    Attributes
    ----------
    label : str
        Name in the results.
    kind : {"agent", "sb3", "prefixed", "object"}
        A named controller of :mod:`agents`, an SB3 model zip, a ``prefix:PATH`` of
        :data:`CONTROLLER_PREFIXES`, or a ``predict`` object.
    spec : str or object
        The name, the ``[algo:]path``, the ``prefix:PATH``, or the object.
    config : dict
        Controller configuration (``agents`` controllers only).
    """

    label: str
    kind: Literal["agent", "sb3", "prefixed", "object"]
    spec: Any
    config: dict[str, Any] = field(default_factory=dict)

    def key(self) -> dict[str, Any]:
        """Return a JSON-able description identifying the controller (for resuming)."""
        if self.kind == "object":
            spec = f"{type(self.spec).__module__}.{type(self.spec).__qualname__}"
        elif self.kind in ("sb3", "prefixed"):  # a retrained model at the same path is a new run
            path = Path(str(self.spec).split(":", 1)[-1])
            st = path.stat() if path.exists() else None
            spec = [str(self.spec), st.st_size if st else None, st.st_mtime_ns if st else None]
        elif self.kind == "prefixed":
            path = Path(str(self.spec).split(":", 1)[1])
            files = sorted(path.glob("*")) if path.is_dir() else [path]
            spec = [str(self.spec)] + [[str(f), f.stat().st_size, f.stat().st_mtime_ns] for f in files
                                       if f.is_file() and f.suffix in (".zip", ".pkl", ".yaml")]
        else:
            spec = self.spec
        return {"label": self.label, "kind": self.kind, "spec": spec, "config": self.config}


def _is_sb3_spec(s: str) -> bool:
    path = s.split(":", 1)[1] if ":" in s and s.split(":", 1)[0].upper() in SB3_ALGOS else s
    return path.endswith(".zip") or os.path.isfile(path)


def _prefix_of(s: str) -> str | None:
    """The :data:`CONTROLLER_PREFIXES` key of a ``prefix:PATH`` spec, else ``None``."""
    if ":" in s and s.split(":", 1)[0] in CONTROLLER_PREFIXES:
        return s.split(":", 1)[0]
    return None


def resolve_controllers(
    controllers: Sequence[Any] | Mapping[str, Any],
    configs: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[ControllerEntry]:
    """Turn the user's controller list into :class:`ControllerEntry` items (validated).

    Parameters
    ----------
    controllers : sequence or mapping
        Names, SB3 zip paths or ``predict`` objects; a mapping gives ``{label: spec}``.
    configs : mapping, optional
        ``{label: config}`` for named controllers.

    Raises
    ------
    ValueError
        On an unknown controller name (the valid ones are listed), a duplicate label, or a
        config for a controller that is not evaluated.
    """
    if isinstance(controllers, Mapping):
        items = list(controllers.items())
    else:
        items = [(None, c) for c in controllers]
    if not items:
        raise ValueError("no controllers given")
    configs = dict(configs or {})
    valid = available_controllers()
    out: list[ControllerEntry] = []
    for label, spec in items:
        if isinstance(spec, ControllerEntry):
            out.append(spec)
            continue
        if isinstance(spec, os.PathLike):
            spec = os.fspath(spec)
        if isinstance(spec, str):
            if spec in valid:
                kind = "agent"
                lab = label or spec
            elif _prefix_of(spec) is not None:
                kind = "prefixed"
                lab = label or spec
            elif _is_sb3_spec(spec):
                kind = "sb3"
                lab = label or Path(spec.split(":", 1)[-1]).stem
            else:
                raise ValueError(
                    f"unknown controller {spec!r}; valid controllers are {valid}, "
                    f"'<prefix>:PATH' with a prefix in {sorted(CONTROLLER_PREFIXES)}, "
                    "a path to a stable-baselines3 model .zip, or an object with predict()"
                )
        elif callable(getattr(spec, "predict", None)):
            kind = "object"
            lab = label or getattr(spec, "name", None) or type(spec).__name__
        else:
            raise ValueError(
                f"controller {spec!r} is neither a name, a model path nor an object with predict()"
            )
        out.append(ControllerEntry(str(lab), kind, spec, dict(configs.get(str(lab), {}) or {})))
    labels = [e.label for e in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ValueError(f"duplicate controller label(s) {dup}; give a mapping {{label: controller}}")
    extra = sorted(set(configs) - set(labels))
    if extra:
        raise ValueError(
            f"config given for controller(s) {extra} that are not evaluated; evaluated: {labels}"
        )
    for e in out:
        if e.config and e.kind != "agent":
            raise ValueError(f"controller {e.label!r} ({e.kind}) takes no config; got {sorted(e.config)}")
    return out


def _guess_sb3_algo(data: Mapping[str, Any]) -> str | None:
    """Guess the SB3 algorithm of a saved model from its ``data`` (policy module, hyperparameters)."""
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for name in ("SAC", "TD3"):  # DDPG models use TD3's policy and load as TD3
        if f".{name.lower()}." in f".{module}.":
            return name
    if "clip_range" in data:
        return "PPO"
    if "normalize_advantage" in data or "use_rms_prop" in data:
        return "A2C"
    return None


def load_sb3_model(spec: str) -> Any:
    """Load a stable-baselines3 model from ``[algo:]path.zip`` (SB3 imported only here).

    The algorithm is read from the zip's ``data`` (the policy class's module, PPO's ``clip_range``)
    unless named.

    Raises
    ------
    ImportError
        If stable-baselines3 is not installed.
    """
    algo: str | None = None
    path = spec
    if ":" in spec and spec.split(":", 1)[0].upper() in SB3_ALGOS:
        algo, path = spec.split(":", 1)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"SB3 model file {path!r} does not exist")
    try:
        sb3 = importlib.import_module("stable_baselines3")
    except ImportError as err:
        raise ImportError(
            f"controller {spec!r} is a stable-baselines3 model but SB3 is not installed: "
            "pip install 'ehagym[rl]'"
        ) from err
    if algo is None:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data").decode())
        algo = _guess_sb3_algo(data)
        if algo is None:
            raise ValueError(f"{path}: cannot tell the SB3 algorithm from the saved data; use 'algo:{path}' "
                             f"with algo one of {[a.lower() for a in SB3_ALGOS]}")
    return getattr(sb3, algo.upper()).load(path, device="cpu")


def build_controller(entry: ControllerEntry, env: Any) -> Any:
    """Instantiate the controller of ``entry`` for ``env``."""
    if entry.kind == "agent":
        agents = importlib.import_module("agents")
        if not hasattr(agents, "make_controller"):
            agents = importlib.import_module("agents.base")
        return agents.make_controller(entry.spec, env, config=dict(entry.config) or None)
    if entry.kind == "sb3":
        return load_sb3_model(str(entry.spec))
    if entry.kind == "prefixed":
        prefix, path = str(entry.spec).split(":", 1)
        mod, attr = CONTROLLER_PREFIXES[prefix].split(":")
        return getattr(importlib.import_module(mod), attr)(path, env)
    return copy.deepcopy(entry.spec)


# ---- one episode --------------------------------------------------------------------------------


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

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping (floats round-trip exactly)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["actuators"] = [_json_floats(a.as_dict()) for a in self.actuators]
        d["feasibility_margin"] = _json_float(self.feasibility_margin)
        d["failure"] = None if self.failure is None else self.failure.as_dict()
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
    label, seed = task.entry.label, int(task.seed)
    infos: list[Mapping[str, Any]] = []
    ctx: dict[str, Any] = {"dt": 0.0, "u_max": None, "p_s": None, "p_r": None, "fm": None}

    def analysis(reason: str | None, term_reason: str | None) -> FailureAnalysis:
        return _analyze(infos, ctx, failure_reason(reason, term_reason))

    def failed(reason: str, n_steps: int = 0, fm: float | None = None) -> EpisodeOutcome:
        fm = fm if fm is not None else ctx["fm"]
        res = EpisodeResult(
            label, seed, "failed", reason, n_steps, False, fm, fm is None or fm >= 0.0,
            wall_time_s=time.perf_counter() - t0, failure=analysis(reason, None),
        )
        return EpisodeOutcome(res)

    try:
        _, info0 = env.reset(seed=seed)
        episode = info0["episode"]
        obs, info0 = env.reset(options={"episode": episode})
        uw = env.unwrapped
        n_act = int(uw.n_actuators)
        dt = float(uw.dt)
        v = _actuator_v(env, n_act)
        ctx.update(_failure_context(uw, episode, info0, n_act, dt))
        act_shape = env.action_space.shape
        try:
            ctrl = build_controller(task.entry, env)
            if hasattr(ctrl, "reset") and task.entry.kind != "sb3":
                ctrl.reset()
        except Exception as err:  # noqa: BLE001 - reported as the episode's failure
            return failed(f"controller could not be built: {type(err).__name__}: {err}")
        state = None
        episode_start = np.ones((1,), dtype=bool)
        terminated = False
        term_reason: str | None = None
        for k in range(task.max_steps):
            try:
                action, state = ctrl.predict(
                    obs, state=state, episode_start=episode_start, deterministic=True
                )
            except Exception as err:  # noqa: BLE001 - reported as the episode's failure
                tb = traceback.format_exception_only(type(err), err)[-1].strip()
                return failed(f"controller raised at step {k}: {tb}", k)
            episode_start = np.zeros((1,), dtype=bool)
            a = np.asarray(action, dtype=float).reshape(act_shape)
            if not np.all(np.isfinite(a)):
                return failed(f"controller returned a non-finite action {a.tolist()} at step {k}", k)
            a = np.clip(a, -1.0, 1.0).astype(env.action_space.dtype)
            obs, _, term, trunc, info = env.step(a)
            infos.append(info)
            if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(np.asarray(info["e"], dtype=float)))):
                return failed(f"non-finite plant signal at step {k} (the plant diverged)", k + 1)
            if term or trunc:
                terminated = bool(term)
                if terminated:
                    term_reason = str(info.get("termination_reason") or "terminated")
                break
        trace = EpisodeTrace(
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
            return failed(f"non-finite metrics {bad}", len(infos), fm)
        res = EpisodeResult(
            label, seed, status, reason, len(infos), terminated, fm, fm is None or fm >= 0.0, acts,
            termination_reason=term_reason, wall_time_s=time.perf_counter() - t0,
            failure=analysis(reason, term_reason) if status == "failed" else None,
        )
        log = None
        if task.record:
            log = _log_arrays(ctrl.log()) if callable(getattr(ctrl, "log", None)) else {}
        return EpisodeOutcome(res, trace if task.record else None, log)
    finally:
        env.close()


# ---- aggregation and results --------------------------------------------------------------------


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
            "headline": _clean_json(self.headline),
            "feasible": _clean_json(self.feasible.as_dict()),
            "infeasible": _clean_json(self.infeasible.as_dict()),
            "failures": rows,
        }


def _clean_json(obj: Any) -> Any:
    """Replace non-finite floats by ``None`` recursively (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: _clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean_json(v) for v in obj]
    return obj


def summarize_controller(
    label: str, episodes: Sequence[EpisodeResult], n_actuators: int, *, seed: int = 0
) -> ControllerSummary:
    """Aggregate one controller's episodes, keeping infeasible and failed ones apart."""
    ok = [e for e in episodes if e.status == "ok"]
    feas = [e for e in ok if e.feasible]
    infeas = [e for e in ok if not e.feasible]

    def group(eps: Sequence[EpisodeResult]) -> GroupSummary:
        return summarize_group(
            [[a.as_dict() for a in e.actuators] for e in eps],
            [e.feasibility_margin for e in eps],
            n_actuators,
            seed=seed,
        )

    failed = [e for e in episodes if e.status != "ok"]
    return ControllerSummary(
        controller=label,
        n_episodes=len(episodes),
        n_ok=len(ok),
        n_failed=len(episodes) - len(ok),
        n_infeasible=len(infeas),
        n_terminated=sum(e.terminated for e in episodes),
        feasible=group(feas),
        infeasible=group(infeas),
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


@dataclass
class EvaluationResult:
    """Everything :func:`evaluate` produced.

    Attributes
    ----------
    env_id : str
        Environment id.
    env_kwargs : dict
        Environment keyword arguments.
    seeds : list of int
        Episode seeds.
    controllers : list of str
        Controller labels, in order.
    n_actuators : int
        Actuators per episode.
    transient, t_end : float, float or None
        Evaluation window [s].
    episodes : list of EpisodeResult
        One per (controller, seed), ordered by controller then seed.
    summaries : dict of str to ControllerSummary
        Per controller.
    n_computed, n_reused : int
        Episodes computed in this call and reused from ``out`` (``resume=True``).
    traces : dict
        ``{(label, seed): (EpisodeTrace, log)}`` when ``record=True``.
    """

    env_id: str
    env_kwargs: dict[str, Any]
    seeds: list[int]
    controllers: list[str]
    n_actuators: int
    transient: float
    t_end: float | None
    episodes: list[EpisodeResult]
    summaries: dict[str, ControllerSummary]
    n_computed: int = 0
    n_reused: int = 0
    controller_configs: dict[str, dict[str, Any]] = field(default_factory=dict)
    traces: dict[tuple[str, int], tuple[EpisodeTrace, dict[str, Any]]] = field(
        default_factory=dict, repr=False, compare=False
    )

    def episode(self, controller: str, seed: int) -> EpisodeResult:
        """Return the result of ``controller`` on ``seed``."""
        for e in self.episodes:
            if e.controller == controller and e.seed == seed:
                return e
        raise KeyError((controller, seed))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping of the whole result (without traces)."""
        return _clean_json(
            {
                "format_version": FORMAT_VERSION,
                "env_id": self.env_id,
                "env_kwargs": self.env_kwargs,
                "controller_configs": self.controller_configs,
                "seeds": self.seeds,
                "controllers": self.controllers,
                "n_actuators": self.n_actuators,
                "window": {"transient_s": self.transient, "t_end_s": self.t_end},
                "n_computed": self.n_computed,
                "n_reused": self.n_reused,
                "summaries": {k: s.as_dict() for k, s in self.summaries.items()},
                "episodes": [e.to_dict() for e in self.episodes],
            }
        )

    def episodes_csv(self) -> str:
        """One row per (controller, seed, actuator) with every metric (SI units)."""
        buf = io.StringIO()
        names = list(METRICS)
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["controller", "seed", "actuator", "status", "feasible", "terminated",
                    "feasibility_margin", "n_steps", *names, "reason"])
        for e in self.episodes:
            rows = e.actuators if e.actuators else [None] * self.n_actuators
            for i, a in enumerate(rows):
                vals = [repr(getattr(a, n)) if a is not None else "" for n in names]
                fm = "" if e.feasibility_margin is None else repr(e.feasibility_margin)
                w.writerow([e.controller, e.seed, i, e.status, e.feasible, e.terminated, fm, e.n_steps,
                            *vals, e.reason or ""])
        return buf.getvalue()

    def summary_csv(self) -> str:
        """One row per (controller, group, actuator, metric) with the statistics (SI units)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["controller", "group", "actuator", "metric", "n", "mean", "std", "median", "worst",
                    "ci_low", "ci_high"])
        for label, s in self.summaries.items():
            for gname, g in (("feasible", s.feasible), ("infeasible", s.infeasible)):
                for i, act in enumerate(g.actuators):
                    for m, st in act.items():
                        w.writerow([label, gname, i, m, st.n, st.mean, st.std, st.median, st.worst,
                                    st.ci_low, st.ci_high])
                for m, st in g.episode.items():
                    w.writerow([label, gname, "", m, st.n, st.mean, st.std, st.median, st.worst,
                                st.ci_low, st.ci_high])
        return buf.getvalue()

    def to_markdown(self, metrics: Sequence[str] | None = None) -> str:
        """Markdown summary tables (one per actuator), in display units.

        Each cell is ``mean ± std [95 % CI] (worst)`` over the feasible, successful episodes.
        """
        names = check_metric_names(metrics) if metrics else [*TABLE_METRICS, *EPISODE_METRICS]
        act_names = [n for n in names if n in METRICS]
        lines = [
            f"Evaluation of {', '.join(self.controllers)} on `{self.env_id}`, {len(self.seeds)} seeds, "
            f"window t >= {self.transient} s" + (f", t <= {self.t_end} s" if self.t_end else "") + ".",
            "",
            "Cells: mean ± std [95 % bootstrap CI of the mean] (worst case), over feasible, "
            "successful episodes; infeasible and failed episodes are counted apart.",
            "",
        ]
        show_fm = "feasibility_margin" in names
        head = ["controller", "ok", "failed", "infeasible"] + [
            f"{n} ({METRICS[n].display_unit})" for n in act_names
        ] + (["feasibility_margin (bar)"] if show_fm else [])
        for i in range(self.n_actuators):
            lines.append(f"### {actuator_names(self.n_actuators)[i].capitalize()}")
            lines.append("")
            lines.append("| " + " | ".join(head) + " |")
            lines.append("|" + "---|" * len(head))
            for label in self.controllers:
                s = self.summaries[label]
                failed = f"{s.n_failed} ({s.n_terminated} terminated)" if s.n_terminated else str(s.n_failed)
                cells = [label, str(s.n_ok - s.n_infeasible), failed, str(s.n_infeasible)]
                for n in act_names:
                    st = s.feasible.actuators[i][n] if s.feasible.actuators else None
                    cells.append(_fmt_stat(st, METRICS[n].display_scale))
                if show_fm:
                    spec = EPISODE_METRICS["feasibility_margin"]
                    cells.append(_fmt_stat(s.feasible.episode.get("feasibility_margin"), spec.display_scale))
                lines.append("| " + " | ".join(cells) + " |")
            lines.append("")
        lines += self._robustness_markdown()
        lines += self._failures_markdown()
        return "\n".join(lines)

    def _robustness_markdown(self) -> list[str]:
        tr = self.transient
        lines = [
            "### Robustness",
            "",
            f"Failures among the feasible episodes; violation shares (start t < {tr} s / window "
            f"t >= {tr} s, %) and RMS error, means over the finished feasible episodes and the actuators.",
            "",
            "| controller | feasible | failed (feasible) | failed (infeasible) | "
            + " | ".join(f"{name} (start / window, %)" for name, _, _ in VIOLATION_METRICS)
            + " | RMS error (mm) |",
            "|" + "---|" * (5 + len(VIOLATION_METRICS)),
        ]
        for label in self.controllers:
            h = self.summaries[label].headline
            if not h:
                continue
            share = h["failed_feasible_share"]
            failed = "-"
            if math.isfinite(share):
                failed = f"{h['n_failed_feasible']} ({_fmt_num(100.0 * share)} %)"
            cells = [f"`{label}`", str(h["n_feasible"]), failed, str(h["n_failed_infeasible"])]
            for _, window, start in VIOLATION_METRICS:
                cells.append(f"{_fmt_num(100.0 * h[start])} / {_fmt_num(100.0 * h[window])}")
            cells.append(_fmt_num(1e3 * h["rmse"]))
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        return lines

    def _failures_markdown(self) -> list[str]:
        rows = []
        for lab, s in self.summaries.items():
            analyses = s.failure_analyses or tuple((sd, None, None) for sd, _ in s.failures)
            for (seed, msg), (_, feas, fa) in zip(s.failures, analyses, strict=True):
                rows.append((lab, seed, feas, fa, msg))
        if not rows:
            return []
        lines = [
            "### Failed episodes",
            "",
            "Actuator 0 is the single EHA or the upper arm, 1 the forearm. First saturation: the earliest "
            "of the valve command at +-u_max, the load pressure at its bounds (x3bar_upper / x3bar_lower), "
            "a chamber at the supply or the return pressure; then the first instant of every other "
            "kind (`ehagym.evaluation.failures`).",
            "",
            "| controller | seed | feasible | reason | actuator | t (s) | first saturation | at (s) | "
            "saturations, first instant (s) | message |",
            "|" + "---|" * 10,
        ]
        for lab, seed, feas, fa, msg in rows:
            if fa is None:
                lines.append(f"| `{lab}` | {seed} | {_yes(feas)} | - | - | - | - | - | - | {msg} |")
                continue
            first = fa.first_saturation
            sats = ", ".join(f"{x.kind}({x.actuator}) {x.t:.3f}" for x in fa.saturations) or "none"
            lines.append(
                f"| `{lab}` | {seed} | {_yes(feas)} | {fa.reason} | "
                f"{'-' if fa.actuator is None else fa.actuator} | {fa.t:.3f} | "
                f"{'none' if first is None else f'{first.kind} ({first.actuator})'} | "
                f"{'-' if first is None else f'{first.t:.3f}'} | {sats} | {msg} |"
            )
        lines.append("")
        clusters = failure_clusters(self.episodes, self.transient)
        if clusters:
            lines += [
                "### Failure clusters",
                "",
                "Failed episodes grouped by reason, failing actuator, time (before / after "
                f"{self.transient} s) and first saturation, counted per controller.",
                "",
                "| reason | actuator | when | first saturation | "
                + " | ".join(f"`{c}`" for c in self.controllers) + " | total |",
                "|" + "---|" * (5 + len(self.controllers)),
            ]
            for c in clusters:
                counts = [str(c["counts"].get(lab, 0)) for lab in self.controllers]
                lines.append(f"| {c['reason']} | {c['actuator']} | {c['when']} | {c['first_saturation']} | "
                             + " | ".join(counts) + f" | {c['total']} |")
            lines.append("")
        return lines

    def save(self, out: str | os.PathLike[str], metrics: Sequence[str] | None = None) -> dict[str, Path]:
        """Write ``summary.json``, ``episodes.csv``, ``summary.csv`` and ``summary.md`` to ``out``.

        Returns
        -------
        dict of str to Path
            The files written.
        """
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        files = {
            "json": out / "summary.json",
            "episodes_csv": out / "episodes.csv",
            "summary_csv": out / "summary.csv",
            "markdown": out / "summary.md",
        }
        atomic_write_text(files["json"], json.dumps(self.to_dict(), indent=1, allow_nan=False))
        atomic_write_text(files["episodes_csv"], self.episodes_csv())
        atomic_write_text(files["summary_csv"], self.summary_csv())
        atomic_write_text(files["markdown"], self.to_markdown(metrics))
        return files


def _yes(flag: bool | None) -> str:
    return "-" if flag is None else ("yes" if flag else "no")


def failure_clusters(episodes: Sequence[EpisodeResult], transient: float) -> list[dict[str, Any]]:
    """Group failed episodes by reason, failing actuator, before/after ``transient`` and first saturation.

    Returns
    -------
    list of dict
        ``{"reason", "actuator", "when", "first_saturation", "counts": {controller: n}, "total",
        "seeds": {controller: [seed, ...]}}``, largest clusters first. ``when`` is ``"t < T"`` or
        ``"t >= T"``; an episode without an analysis (older result files) is grouped by its
        ``termination_reason`` alone.
    """
    groups: dict[tuple[str, str, str, str], dict[str, Any]] = {}
    for e in episodes:
        if e.status == "ok":
            continue
        fa = e.failure
        if fa is None:
            key = (e.termination_reason or "unknown", "-", "-", "-")
        else:
            when = f"t < {transient:g} s" if fa.t < transient else f"t >= {transient:g} s"
            act = "-" if fa.actuator is None else str(fa.actuator)
            first = "none" if fa.first_saturation is None else (
                f"{fa.first_saturation.kind} ({fa.first_saturation.actuator})")
            key = (fa.reason, act, when, first)
        g = groups.setdefault(key, {"reason": key[0], "actuator": key[1], "when": key[2],
                                    "first_saturation": key[3], "counts": {}, "seeds": {}, "total": 0})
        g["counts"][e.controller] = g["counts"].get(e.controller, 0) + 1
        g["seeds"].setdefault(e.controller, []).append(e.seed)
        g["total"] += 1
    return sorted(groups.values(), key=lambda g: (-g["total"], g["reason"], g["actuator"], g["when"],
                                                  g["first_saturation"]))


def _fmt_stat(st: Any, scale: float) -> str:
    if st is None or st.n == 0:
        return "-"
    f = _fmt_num
    return (f"{f(st.mean * scale)} ± {f(st.std * scale)} [{f(st.ci_low * scale)}, {f(st.ci_high * scale)}] "
            f"({f(st.worst * scale)})")


def _fmt_num(x: float) -> str:
    if not math.isfinite(x):
        return "nan"
    if x != 0 and (abs(x) < 1e-2 or abs(x) >= 1e4):
        return f"{x:.2e}"
    return f"{x:.3f}"


# ---- files --------------------------------------------------------------------------------------


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically: a temporary file in the same folder, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _run_key(env_id: str, env_kwargs: Mapping[str, Any], entry: ControllerEntry, transient: float,
             t_end: float | None) -> str:
    blob = json.dumps(
        {"v": FORMAT_VERSION, "env_id": env_id, "env_kwargs": env_kwargs, "controller": entry.key(),
         "transient": transient, "t_end": t_end},
        sort_keys=True, default=repr,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _episode_path(out: Path, label: str, seed: int) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
    return out / "episodes" / safe / f"seed_{seed}.json"


def _load_episode(path: Path, key: str) -> EpisodeResult | None:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if d.get("run_key") != key:
        return None
    try:
        return EpisodeResult.from_dict(d["result"])
    except (KeyError, TypeError, ValueError):
        return None


# ---- the runner ---------------------------------------------------------------------------------


def _iter_local(tasks: Sequence[EpisodeTask], workers: int) -> Iterable[EpisodeOutcome]:
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield run_episode(t)
        return
    # spawn: fresh interpreters (no inherited threads or state), the same imports as Ray workers
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx)
    try:
        futs = [pool.submit(run_episode, t) for t in tasks]
        for f in as_completed(futs):
            yield f.result()
    finally:
        # on an error or an abandoned run, drop the episodes not started yet instead of running them
        pool.shutdown(wait=True, cancel_futures=True)


def _iter_ray(tasks: Sequence[EpisodeTask], address: str | None,
              init_kwargs: Mapping[str, Any] | None) -> Iterable[EpisodeOutcome]:
    try:
        ray = importlib.import_module("ray")
    except ImportError as err:
        raise ImportError("backend='ray' needs ray: pip install 'ehagym[ray]'") from err
    if not ray.is_initialized():
        kw = {"include_dashboard": False, "log_to_driver": False}
        kw.update(init_kwargs or {})
        ray.init(address=address, **kw)
    remote = ray.remote(num_cpus=1)(run_episode)
    pending = [remote.remote(t) for t in tasks]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:  # an error or an abandoned run: do not leave tasks running
            ray.cancel(ref)


def evaluate(
    controllers: Sequence[Any] | Mapping[str, Any],
    env_id: str,
    seeds: Iterable[int],
    *,
    env_kwargs: Mapping[str, Any] | None = None,
    controller_configs: Mapping[str, Mapping[str, Any]] | None = None,
    transient: float = DEFAULT_TRANSIENT,
    t_end: float | None = None,
    workers: int | None = None,
    backend: Backend = "local",
    ray_address: str | None = None,
    ray_init_kwargs: Mapping[str, Any] | None = None,
    out: str | os.PathLike[str] | None = None,
    resume: bool = False,
    record: bool = False,
    progress: bool = False,
    bootstrap_seed: int = 0,
    max_steps: int = 10_000_000,
    on_episode: Callable[[EpisodeResult], None] | None = None,
) -> EvaluationResult:
    """Evaluate controllers on the same randomized episodes, one per seed.

    Parameters
    ----------
    controllers : sequence or mapping
        Controller names of :mod:`agents`, SB3 model zips (``[algo:]path.zip``) or objects with
        ``predict``; a mapping ``{label: controller}`` names them.
    env_id : str
        Gymnasium id (``"ehagym/EHA-v0"``, ``"ehagym/HydraulicArm-v0"``, or ``"module:Id"``).
    seeds : iterable of int
        One episode per seed; every controller runs on each.
    env_kwargs : mapping, optional
        Keyword arguments of :func:`gymnasium.make` (episode length, randomization, sensors...).
    controller_configs : mapping, optional
        ``{label: config}`` passed to :func:`agents.make_controller`.
    transient : float
        Initial transient excluded from the metrics [s].
    t_end : float or None
        End of the metric window [s] (``None``: end of the episode).
    workers : int or None
        Local worker processes (``None``: one per CPU; 1: run in this process).
    backend : {"local", "ray"}
        Where episodes run.
    ray_address : str or None
        ``ray.init(address=...)`` of a running cluster (``None``: start a local Ray instance
        unless one is already initialized).
    ray_init_kwargs : mapping, optional
        Extra arguments to ``ray.init``.
    out : path, optional
        Folder for the per-episode files (written atomically as each episode finishes).
    resume : bool
        Reuse the episode files in ``out`` made by the same configuration; compute only the rest.
    record : bool
        Keep every episode's trace and controller log in :attr:`EvaluationResult.traces`.
    progress : bool
        Show a tqdm progress bar.
    bootstrap_seed : int
        Seed of the bootstrap confidence intervals.
    max_steps : int
        Safety cap on steps per episode.
    on_episode : callable, optional
        Called with each finished :class:`EpisodeResult` (after it is written).

    Returns
    -------
    EvaluationResult
        Per-episode results and per-controller summaries.

    Raises
    ------
    ValueError
        On an unknown env id, env option, controller or backend (the valid choices are listed).
    """
    if backend not in ("local", "ray"):
        raise ValueError(f"unknown backend {backend!r}; valid backends are ['local', 'ray']")
    seeds = [int(s) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise ValueError("seeds must be distinct")
    if not seeds:
        raise ValueError("no seeds given")
    env_kwargs = dict(env_kwargs or {})
    entries = resolve_controllers(controllers, controller_configs)

    # Dry run in this process: validates the env id and options and the controller configs
    # (unknown keys raise here, with the valid ones listed, before any worker starts).
    _import_envs()
    env = make_env(env_id, env_kwargs)
    try:
        env.reset(seed=seeds[0])
        n_act = int(env.unwrapped.n_actuators)
        for e in entries:
            if e.kind in ("agent", "prefixed"):
                build_controller(e, env)
    finally:
        env.close()

    keys = {e.label: _run_key(env_id, env_kwargs, e, transient, t_end) for e in entries}
    out_path = Path(out) if out is not None else None
    done: dict[tuple[str, int], EpisodeResult] = {}
    if out_path is not None:
        if resume:
            for e in entries:
                for s in seeds:
                    r = _load_episode(_episode_path(out_path, e.label, s), keys[e.label])
                    if r is not None:
                        done[(e.label, s)] = r
        elif (out_path / "episodes").exists():
            shutil.rmtree(out_path / "episodes")
        atomic_write_text(
            out_path / "run.json",
            json.dumps({"env_id": env_id, "env_kwargs": env_kwargs, "seeds": seeds, "transient": transient,
                        "t_end": t_end, "controllers": [e.key() for e in entries], "run_keys": keys},
                       indent=1, default=repr),
        )
    n_reused = len(done)
    tasks = [
        EpisodeTask(env_id, env_kwargs, e, s, transient, t_end, record, max_steps)
        for e in entries for s in seeds if (e.label, s) not in done
    ]
    if backend == "ray":
        stream = _iter_ray(tasks, ray_address, ray_init_kwargs)
    else:
        stream = _iter_local(tasks, workers if workers is not None else (os.cpu_count() or 1))

    traces: dict[tuple[str, int], tuple[EpisodeTrace, dict[str, Any]]] = {}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), desc="episodes", unit="ep", disable=None)
    try:
        for outcome in stream:
            r = outcome.result
            done[(r.controller, r.seed)] = r
            if out_path is not None:
                payload = {"run_key": keys[r.controller], "result": r.to_dict()}
                atomic_write_text(_episode_path(out_path, r.controller, r.seed),
                                  json.dumps(_clean_json(payload), allow_nan=False))
            if record and outcome.trace is not None:
                traces[(r.controller, r.seed)] = (outcome.trace, outcome.log or {})
            if on_episode is not None:
                on_episode(r)
            if bar is not None:
                bar.update(1)
                if r.status != "ok":
                    bar.write(f"episode {r.controller} seed {r.seed} failed: {r.reason}")
    finally:
        if bar is not None:
            bar.close()

    episodes = [done[(e.label, s)] for e in entries for s in seeds]
    summaries = {
        e.label: summarize_controller(e.label, [x for x in episodes if x.controller == e.label], n_act,
                                      seed=bootstrap_seed)
        for e in entries
    }
    return EvaluationResult(
        env_id=env_id,
        env_kwargs=env_kwargs,
        seeds=seeds,
        controllers=[e.label for e in entries],
        n_actuators=n_act,
        transient=transient,
        t_end=t_end,
        episodes=episodes,
        summaries=summaries,
        n_computed=len(tasks),
        n_reused=n_reused,
        controller_configs={e.label: e.config for e in entries if e.config},
        traces=traces,
    )

