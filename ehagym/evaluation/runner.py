"""Fair, reproducible evaluation of controllers on randomized episodes.

:func:`evaluate` runs every controller on exactly the same episodes: for each seed ``s`` the
environment draws its plant, payload, load, reference and sensor seed with ``reset(seed=s)``, and
each controller then runs on that draw replayed with ``reset(options={"episode": info["episode"]})``.
The (controller, seed) episodes run in batches through the one batched episode loop
(:func:`ehagym.evaluation.episode.run_batch`, grouped by :func:`~ehagym.evaluation.episode.make_batches`)
on one executor per call (:mod:`ehagym.evaluation.executors`); an episode's result depends only on
its pair, not on its batch, the number of workers or the backend: on one machine the results are
identical bit for bit with ``workers=1`` (in this process), ``workers=N`` (local processes,
``spawn`` start method) and ``backend="ray"`` (tested). Across machines, numpy's elementwise
float64 operations are IEEE exact, but vectorized libm calls (``exp``, ``sqrt`` via SIMD paths) and
numba-compiled kernels may differ in the last bits between CPUs, and the error-controlled
sub-stepping (rtol 1e-6) can turn such a difference into a different step size: expect metric
agreement to about the integrator tolerance (1e-6 relative) for tracking controllers, and larger
differences where a controller switches bang-bang.

Controllers are given as specs of the controller registry (:mod:`ehagym.registry`):

* ``NAME``: a registered name (``"pi"``, ``"qlf_dob"``, ``"blf_dsc"``, ...; ``ehagym.registry.
  controller_names()`` lists them);
* ``SCHEME:PATH``: ``"residual:models/x"`` (a residual RL policy on its analytic base controller),
  ``"sb3:SAC:runs/x/model.zip"`` (a stable-baselines3 model; SB3 is imported only when one is built);
* or any object with ``predict(obs, state, episode_start, deterministic) -> (action, state)``
  (deep-copied for every episode; it must be picklable to run in worker processes or on Ray).

An episode whose controller raises, returns a non-finite action, drives the plant to a
non-finite state, or makes the env terminate it (end stop, cavitation) is marked ``failed`` with
the reason, and the run goes on; failed episodes are never aggregated, and infeasible ones
(negative feasibility margin) are aggregated apart. Each failed episode carries a
:class:`~ehagym.evaluation.failures.FailureAnalysis` (when, which actuator, why, and what saturated
first before it), listed with the failure clusters in ``summary.md``. With ``out=DIR`` the run
computes into ``DIR/.staging``: each finished episode is written atomically (temporary file +
:func:`os.replace`) to ``.staging/episodes/<controller>/seed_<s>.json``, and the staged run replaces
the results of ``DIR`` only when it has finished (:func:`commit_run`), so a failed or killed run
leaves them as they were; ``resume=True`` reuses the staged files of a killed run and the results'
files when they were produced by the same content (the controller's config and every file it is
built from, the env settings, the seed, the metric window and the package version) and recomputes
the rest.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from ehagym.envs.registration import available_envs, make_env
from ehagym.evaluation import cache, executors
from ehagym.evaluation.controllers import (
    ControllerEntry,
    available_controllers,
    build_controller,
    resolve_controllers,
)
from ehagym.evaluation.episode import (
    EpisodeOutcome,
    EpisodeResult,
    EpisodeTask,
    make_batches,
    run_batch,
    run_episode,
)
from ehagym.evaluation.lock import locks_folder
from ehagym.evaluation.metrics import DEFAULT_TRANSIENT, EPISODE_METRICS, EpisodeTrace
from ehagym.evaluation.results import FORMAT_VERSION, EvaluationResult, atomic_write_text, failure_clusters
from ehagym.evaluation.stats import ControllerSummary, headline, summarize_controller

__all__ = [
    "EPISODE_METRICS",
    "FORMAT_VERSION",
    "ControllerEntry",
    "ControllerSummary",
    "EpisodeOutcome",
    "EpisodeResult",
    "EpisodeTask",
    "EvaluationResult",
    "STAGING",
    "atomic_write_text",
    "available_controllers",
    "commit_run",
    "available_envs",
    "build_controller",
    "evaluate",
    "failure_clusters",
    "headline",
    "make_env",
    "resolve_controllers",
    "run_episode",
    "staging_dir",
    "summarize_controller",
]

Backend = Literal["local", "ray"]


@locks_folder("out", "evaluate")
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
    executor: executors.Executor | None = None,
    max_batch: int | None = None,
    commit: bool = True,
) -> EvaluationResult:
    """Evaluate controllers on the same randomized episodes, one per seed.

    Parameters
    ----------
    controllers : sequence or mapping
        Registry specs (``"pi"``, ``"residual:models/x"``, ``"sb3:SAC:x.zip"``) or objects with
        ``predict``; a mapping ``{label: controller}`` names them.
    env_id : str
        Gymnasium id (``"ehagym/EHA-v0"``, ``"ehagym/HydraulicArm-v0"``, or ``"module:Id"``).
    seeds : iterable of int
        One episode per seed; every controller runs on each.
    env_kwargs : mapping, optional
        Keyword arguments of :func:`gymnasium.make` (episode length, randomization, sensors...).
    controller_configs : mapping, optional
        ``{label: config}``: config overrides of named controllers (:func:`ehagym.registry.make_controller`).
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
        Folder for the per-episode files (written atomically as each episode finishes); held with
        :func:`ehagym.evaluation.lock.folder_lock` for the call (one run at a time per folder).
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
    executor : Executor, optional
        Run the batches on this executor (a command's persistent pool,
        :func:`ehagym.evaluation.executors.open_executor`) instead of one opened for this call
        (``workers``, ``backend``).
    max_batch : int or None
        Most episodes per vector env (``None``: as the memory cap and the workers give,
        :func:`ehagym.evaluation.episode.make_batches`); changes no number.
    commit : bool
        With ``out``: replace the results of ``out`` by this run's when it has finished
        (:func:`commit_run`). ``False`` leaves them staged in ``out/.staging`` (the caller adds its
        files there and commits), so that a failed or killed run leaves ``out`` as it was.

    Returns
    -------
    EvaluationResult
        Per-episode results and per-controller summaries.

    Raises
    ------
    ValueError
        On an unknown env id, env option, controller or backend (the valid choices are listed).
    ehagym.evaluation.lock.FolderBusyError
        If another process is running on ``out``.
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
    own = executor is None
    ex = executor if executor is not None else executors.open_executor(workers, backend, ray_address,
                                                                     ray_init_kwargs)
    try:
        if own and not resume and len(entries) * len(seeds) >= 4 * ex.workers:
            ex.start(env_id)  # the workers start up while this process checks the run
        n_act = _dry_run(env_id, env_kwargs, entries)
        keys = {e.label: cache.run_key(env_id, env_kwargs, e, transient, t_end) for e in entries}
        out_path = Path(out) if out is not None else None
        done = _prepare_out(out_path, resume, entries, seeds, keys,
                            {"env_id": env_id, "env_kwargs": env_kwargs, "seeds": seeds,
                             "transient": transient, "t_end": t_end})
        n_reused = len(done)
        tasks = [
            EpisodeTask(env_id, env_kwargs, e, s, transient, t_end, record, max_steps)
            for e in entries for s in seeds if (e.label, s) not in done
        ]
        batches = make_batches(tasks, ex.parallel, max_batch)
        traces = _consume(ex.map(run_batch, batches), len(tasks), done, out_path, keys, record, on_episode,
                          progress)
    finally:
        if own:
            ex.close(terminate=sys.exc_info()[0] is not None)
    if out_path is not None and commit:
        commit_run(out_path)
    episodes = [done[(e.label, s)] for e in entries for s in seeds]
    summaries = {
        e.label: summarize_controller(e.label, [x for x in episodes if x.controller == e.label], n_act,
                                      seed=bootstrap_seed)
        for e in entries
    }
    return EvaluationResult(
        env_id=env_id, env_kwargs=env_kwargs, seeds=seeds, controllers=[e.label for e in entries],
        n_actuators=n_act, transient=transient, t_end=t_end, episodes=episodes, summaries=summaries,
        n_computed=len(tasks), n_reused=n_reused,
        controller_configs={e.label: e.config for e in entries if e.config}, traces=traces,
    )


def _dry_run(env_id: str, env_kwargs: Mapping[str, Any], entries: Sequence[ControllerEntry]) -> int:
    """Build the env and every spec controller once in this process; return the actuator count.

    Unknown env options and controller config keys raise here, with the valid ones listed, before
    any episode runs. No episode is drawn (a controller is built from the env's nominal
    parameters): a draw would load numba's kernels into this process, which with a worker pool
    never steps an env.
    """
    env = make_env(env_id, env_kwargs)
    try:
        for e in entries:
            if e.kind == "spec":
                build_controller(e, env)
        return int(env.unwrapped.n_actuators)
    finally:
        env.close()


#: Where a run computes inside its ``out`` folder; its content replaces the results only when the
#: run has finished (:func:`commit_run`).
STAGING = ".staging"
#: The result files and folders of a run (what :func:`commit_run` replaces or removes).
RESULT_NAMES = ("episodes", "run.json", "summary.json", "summary.md", "summary.csv", "episodes.csv",
                "boxplots.png")


def staging_dir(out: str | os.PathLike[str]) -> Path:
    """The staging folder of a run into ``out`` (kept after a kill, for ``--resume``)."""
    return Path(out) / STAGING


def commit_run(out: str | os.PathLike[str]) -> list[str]:
    """Replace the results of ``out`` by its staged run's (each entry by one rename); return the names.

    A result the staged run did not produce (e.g. an old ``boxplots.png`` beside a run without
    plots) is removed, so ``out`` holds one run's results. The previous results stay whole until
    each of their entries is replaced (a crash in between leaves some entries of each run, never a
    torn file); the staging folder is removed last.
    """
    out = Path(out)
    stage = staging_dir(out)
    names = sorted(p.name for p in stage.iterdir()) if stage.is_dir() else []
    for name in RESULT_NAMES:
        src, dst = stage / name, out / name
        if src.is_dir():
            old = out / f".old-{name}"
            if old.exists():
                shutil.rmtree(old)
            if dst.exists():
                os.replace(dst, old)
            os.replace(src, dst)
            if old.exists():
                shutil.rmtree(old)
        elif src.exists():
            os.replace(src, dst)
        elif dst.is_dir():
            shutil.rmtree(dst)
        elif dst.exists():
            dst.unlink()
    shutil.rmtree(stage, ignore_errors=True)
    return names


def _prepare_out(out: Path | None, resume: bool, entries: Sequence[ControllerEntry], seeds: Sequence[int],
                 keys: Mapping[str, str], run: Mapping[str, Any]) -> dict[tuple[str, int], EpisodeResult]:
    """Reuse the matching episode files; start the staging folder and its ``run.json``.

    With ``resume`` the episodes of a killed run's staging folder and of the results of ``out``
    that match this run's content are reused: the staging folder keeps its matching files and gets
    copies of the results' (file times kept), everything else in it is removed. Without it the
    staging folder starts empty. The results of ``out`` are never touched here.
    """
    done: dict[tuple[str, int], EpisodeResult] = {}
    if out is None:
        return done
    stage = staging_dir(out)
    if not resume and stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True, exist_ok=True)
    if resume:
        keep: set[Path] = set()
        for folder in (stage, out):
            for e in entries:
                for s in seeds:
                    if (e.label, s) in done:
                        continue
                    path = cache.episode_path(folder, e.label, s)
                    r = cache.load_episode(path, cache.episode_key(keys[e.label], s), e.label, s)
                    if r is not None:
                        done[(e.label, s)] = r
                        staged = cache.episode_path(stage, e.label, s)
                        if folder is out:
                            staged.parent.mkdir(parents=True, exist_ok=True)
                            shutil.copy2(path, staged)
                        keep.add(staged)
        for f in (stage / "episodes").rglob("*") if (stage / "episodes").is_dir() else ():
            if f.is_file() and f not in keep:
                f.unlink()
    atomic_write_text(
        stage / "run.json",
        json.dumps({**run, "controllers": [e.key() for e in entries], "run_keys": dict(keys)},
                   indent=1, default=repr),
    )
    return done


def _consume(stream: Iterable[list[EpisodeOutcome]], n_tasks: int, done: dict[tuple[str, int], EpisodeResult],
             out: Path | None, keys: Mapping[str, str], record: bool,
             on_episode: Callable[[EpisodeResult], None] | None,
             progress: bool) -> dict[tuple[str, int], tuple[EpisodeTrace, dict[str, Any]]]:
    """Store each finished batch's episodes (atomically under ``out``, in ``done``); return the traces."""
    traces: dict[tuple[str, int], tuple[EpisodeTrace, dict[str, Any]]] = {}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_tasks, desc="episodes", unit="ep", disable=None)
    try:
        for outcome in _written(stream, out, keys):
            r = outcome.result
            done[(r.controller, r.seed)] = r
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
    return traces


def _written(stream: Iterable[list[EpisodeOutcome]], out: Path | None,
             keys: Mapping[str, str]) -> Iterable[EpisodeOutcome]:
    """Each batch's outcomes once its episode files are written (together: :func:`cache.write_episodes`)."""
    for batch in stream:
        if out is not None:
            cache.write_episodes(staging_dir(out), [(keys[o.result.controller], o.result) for o in batch])
        yield from batch
