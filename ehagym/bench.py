"""``ehagym bench``: the speed suite as one command printing JSON, with its speed peer in the same run.

The reference is gym-electric-motor (the ``bench`` extra, :data:`PEER_VERSION`, its default
solver), env :data:`PEER_ID` under uniform random actions through ``gem.make`` (Gymnasium default
wrappers), timed in the same process, interleaved with ehagym's runs so that a loaded machine
slows both alike; every ratio is against the peer's median of the same run. All rates are wall
clock (``time.perf_counter``). Rows (``result["rows"]``, each a dict with ``group`` and ``name``):

``single``
    ``gym.make`` (default wrappers) of each env and the peer, uniform random actions, resets
    included: the median of :data:`REPEATS` runs, interleaved peer / arm / EHA / arm with the
    bench effects on (:func:`nominal_effects`, the row's ``effects``).
``vector``
    ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` at N = 1, 16, 256, 1024, in
    tracking (every sub-env under a vectorized P law on its measured error, ``a = -50 V/m e``) and
    with uniform random actions, on 1 and 2 threads (``threads=``; batches below
    ``jit.PARALLEL_MIN`` envs run serially either way): env steps per second, the median of
    :data:`VECTOR_REPEATS` runs (all of them in ``runs_steps_per_s``). The arm at N = 256 in
    tracking on 2 threads also with the bench effects on (:func:`nominal_effects`, the row's
    ``effects``), its runs interleaved with those of the effects-off row, :data:`REPEATS` of each
    (the ratio of the two is a target).
``kernel``
    The compiled plant kernel alone (``arm_kernels.arm_step_batch`` /
    ``eha_kernels.eha_step_batch``, parallel, 2 threads) replaying the states, voltages and loads
    recorded from the vector env at N = 256 in the same regime, in the vector env's median run:
    the physics' own batched rate, the ceiling of the vector env's.
``harness``
    The evaluation harness as users run it, each as env steps per wall second and as the ratio to
    the arm vector env's tracking rate (N = 256, 2 threads) measured in the same run: ``evaluate``,
    the command :data:`EVALUATE_ARGS` in a fresh interpreter (default workers, numba's cache
    warm), timed from start to exit; ``tune``, a study of :data:`TUNE_TRIALS` trials of
    :data:`TUNE_PLANTS` training plants each (``ehagym tune``'s :func:`ehagym.evaluation.tuning.cli.
    run_study`, default workers, no re-score: ``top_k`` 1 on 1 plant), its trials' env steps over
    their wall time (``wall_time_trials_s``).
``compile``
    A fresh interpreter importing ehagym and stepping both envs (single and a parallel vector env):
    ``cold`` with an empty numba cache (everything compiles), ``warm`` with the cache it left.
``entry points``
    Rows from other packages: every entry point of the group ``ehagym.bench_rows`` is a callable
    returning a list of row dicts (called with ``quick=`` when it accepts it); ehagym never imports
    those packages itself (the controllers' rows come from ``agents`` this way).

Every rate row has ``steps_per_s`` and ``sim_s_per_wall_s`` (simulated seconds, summed over envs,
per wall second); single and vector rows add ``steps_per_cpu_s`` (per CPU second of this process,
all threads), which tells how much of the machine the run got on a shared box.
``result["done_when"]`` holds the speed ratios of the targets.
``--readme PATH`` rewrites the part of ``PATH`` between ``<!-- bench:begin -->`` and
``<!-- bench:end -->`` with the tables of :func:`markdown`.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ENTRY_POINT_GROUP", "PEER_ID", "PEER_VERSION", "add_arguments", "main", "markdown",
           "nominal_effects", "run"]

#: The speed peer: gym-electric-motor's continuous current control of a PMSM.
PEER_ID = "Cont-CC-PMSM-v0"
#: The pinned peer version (the ``bench`` extra).
PEER_VERSION = "3.0.3"
#: Entry-point group of the rows other packages add.
ENTRY_POINT_GROUP = "ehagym.bench_rows"
#: Interleaved repeats of the single-env comparison.
REPEATS = 5
#: Repeats of each vector-env row (its median run is reported); the case timed with and without
#: the bench effects runs :data:`REPEATS` times each, as the single envs do.
VECTOR_REPEATS = 3
IDS = ("ehagym/HydraulicArm-v0", "ehagym/EHA-v0")
VECTOR_NS = (1, 16, 256, 1024)
THREADS = (1, 2)
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"
#: The evaluate workload of the harness rows (``ehagym evaluate`` arguments).
EVALUATE_ARGS = ("--env", "ehagym/HydraulicArm-v0", "--controllers", "pi,qlf_dob,blf_dsc", "--episodes",
                 "100", "--seed", "940000", "--set", "env.randomize=paper_bounds", "--set",
                 "env.episode_length=3.0")
#: The tuning workload of the harness rows: trials, and training plants per trial.
TUNE_TRIALS, TUNE_PLANTS = 10, 32
#: The vector-env row also timed with the bench effects on: env, N, actions, threads.
EFFECTS_VECTOR = (IDS[0], 256, "tracking", 2)
#: Smallest ratio of an effects-on row's rate to its effects-off row's (the ``*_effects_over_off`` targets).
EFFECTS_TARGET = 0.7


def nominal_effects() -> dict[str, Any]:
    """Every bench effect on at its nominal value: ``RANGES[field][0]`` for each field of ``EffectsConfig``.

    Fields without an entry in :data:`ehagym.scenario.effects.RANGES` stay off.
    """
    import dataclasses

    from ehagym.scenario.effects import RANGES, EffectsConfig

    return {f.name: RANGES[f.name][0] for f in dataclasses.fields(EffectsConfig) if f.name in RANGES}


# ---- single envs, interleaved with the peer ---------------------------------------------------
def _peer() -> tuple[Any, float, str]:
    try:
        import gym_electric_motor as gem
    except ImportError as err:
        raise ImportError(
            f"ehagym bench needs gym-electric-motor=={PEER_VERSION} (pip install 'ehagym[bench]'): {err}"
        ) from err
    env = gem.make(PEER_ID)
    ps = env.unwrapped.physical_system
    solver = type(getattr(ps, "_ode_solver", None)).__name__
    return env, float(ps.tau), solver


def _time_single(env: Any, acts: np.ndarray) -> tuple[float, float, int]:
    """Wall and CPU seconds of ``len(acts)`` steps of a single env (resets included), and the resets."""
    env.reset(seed=0)
    resets = 0
    step, reset = env.step, env.reset
    c0 = time.process_time()
    t0 = time.perf_counter()
    for a in acts:
        out = step(a)
        if out[2] or out[3]:
            reset()
            resets += 1
    return time.perf_counter() - t0, time.process_time() - c0, resets


_EFFECTS = "arm effects on"


def single_rows(n_steps: int, repeats: int = REPEATS) -> list[dict[str, Any]]:
    """The peer and each env, random actions, ``repeats`` interleaved runs; medians and ratios."""
    import gymnasium as gym

    import ehagym  # noqa: F401  (registers the envs)

    peer, tau, solver = _peer()
    envs = {"peer": peer}
    dts = {"peer": tau}
    for env_id in IDS:
        envs[env_id] = gym.make(env_id)
        dts[env_id] = envs[env_id].unwrapped.dt
    effects = nominal_effects()
    envs[_EFFECTS] = gym.make(IDS[0], effects=effects)
    dts[_EFFECTS] = envs[_EFFECTS].unwrapped.dt
    acts = {}
    for name, env in envs.items():
        space = env.action_space
        rng = np.random.default_rng(0)
        acts[name] = rng.uniform(space.low, space.high, (n_steps,) + space.shape).astype(space.dtype)
        _time_single(env, acts[name][:200])  # warm-up: compile, caches
    runs: dict[str, list[float]] = {k: [] for k in envs}
    cpu_runs: dict[str, list[float]] = {k: [] for k in envs}
    resets: dict[str, int] = dict.fromkeys(envs, 0)
    for _ in range(repeats):
        for name, env in envs.items():
            wall, cpu, r = _time_single(env, acts[name])
            runs[name].append(n_steps / wall)
            cpu_runs[name].append(n_steps / cpu)
            resets[name] += r
    peer_rate = statistics.median(runs["peer"])
    rows = []
    names = {"peer": f"{PEER_ID} (gym-electric-motor {PEER_VERSION}, {solver})",
             _EFFECTS: f"{IDS[0]} effects on"}
    for name in envs:
        rate = statistics.median(runs[name])
        row = {
            "group": "single",
            "name": names.get(name, name),
            "env": {"peer": PEER_ID, _EFFECTS: IDS[0]}.get(name, name),
            "actions": "random",
            "steps_per_s": rate,
            "sim_s_per_wall_s": rate * dts[name],
            "runs_steps_per_s": runs[name],
            "steps_per_cpu_s": statistics.median(cpu_runs[name]),
            "resets": resets[name],
            "n_steps": n_steps,
            "ratio_to_peer": rate / peer_rate,
        }
        if name == _EFFECTS:
            row["effects"] = effects
        rows.append(row)
    for env in envs.values():
        env.close()
    return rows


# ---- vector envs and the kernels alone ----------------------------------------------------------
def _actions(venv: Any, obs: np.ndarray, mode: str, rng: np.random.Generator) -> np.ndarray:
    from ehagym.envs import layout

    n, n_act = venv.num_envs, venv.single_action_space.shape[0]
    if mode == "random":
        return rng.uniform(-1.0, 1.0, (n, n_act)).astype(np.float32)
    e = layout.decode(obs, n_act)["e"]
    return np.clip(-50.0 * e, -1.0, 1.0).astype(np.float32)


def _kernel_inputs(plant: str, x: np.ndarray, info: dict[str, Any]) -> tuple[np.ndarray, ...]:
    """The plant kernel's ``(x, u, load)`` for the vector step that started from ``x``."""
    u, load = info["u"], info["load_force"]
    if plant == "eha":
        u, load = u[:, 0], load[:, 0]
    return x, np.ascontiguousarray(u), np.ascontiguousarray(load)


def _vector_run(env_id: str, n: int, mode: str, threads: int, steps: int, kernel_too: bool = False,
                effects: dict[str, Any] | None = None) -> tuple[float, float, Any, float]:
    """Wall seconds of ``steps`` vector steps; with ``kernel_too`` also the plant kernel's alone.

    ``effects`` is the env's ``effects`` argument (``None``: the default, all off).

    Also returns the simulation and the CPU seconds of the vector steps (all threads).

    The kernel (``arm_kernels.arm_step_batch`` / ``eha_kernels.eha_step_batch``, parallel, 2
    threads) replays the states, voltages and loads the vector env integrated, in chunks of 10
    steps interleaved with the vector env's own, so that both see the same machine load. Both are
    warmed up before they are timed (a first call compiles, or loads from numba's cache, and
    starts the thread pool).
    """
    import gymnasium as gym

    from ehagym.physics import arm_kernels, eha_kernels, jit

    kw = {} if effects is None else {"effects": effects}
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", threads=threads, **kw)
    sim = venv.unwrapped._sim
    obs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(0)
    st = sim.stepper
    kernel = arm_kernels.arm_step_batch if st.plant == "arm" else eha_kernels.eha_step_batch
    for _ in range(3):  # warm-up: compile, caches, thread pool
        x = sim.x.copy()
        obs, _, _, _, info = venv.step(_actions(venv, obs, mode, rng))
    if kernel_too:  # the kernel alone too: its first call may compile or load it from the cache
        jit.set_threads(2)
        kernel(*_kernel_inputs(st.plant, x, info), st._packed, st.dt, st.n_sub, st.tol, parallel=True)
    obs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(1)
    wall = k_wall = cpu = 0.0
    done = 0
    while done < steps:
        chunk = min(10, steps - done)
        rec = []
        for _ in range(chunk):
            a = _actions(venv, obs, mode, rng)
            x = sim.x.copy() if kernel_too else None
            c0 = time.process_time()
            t0 = time.perf_counter()
            obs, _, _, _, info = venv.step(a)
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
            if kernel_too:
                rec.append(_kernel_inputs(st.plant, x, info))
        done += chunk
        if kernel_too:
            jit.set_threads(2)
            t0 = time.perf_counter()
            for x, u, load in rec:
                kernel(x, u, load, st._packed, st.dt, st.n_sub, st.tol, parallel=True)
            k_wall += time.perf_counter() - t0
    venv.close()
    return wall, k_wall, sim, cpu


def _vector_rows_of(key: tuple[str, int, str, int], steps: int, runs: list[tuple[float, float, Any, float]],
                    record: bool, effects: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """The vector row of the runs of ``key`` = (env, N, actions, threads); its kernel row if ``record``."""
    from ehagym.physics import jit

    env_id, n, mode, threads = key
    runs = sorted(runs, key=lambda r: r[0])
    wall, k_wall, sim, cpu = runs[len(runs) // 2]
    rate = n * steps / wall
    row = {
        "group": "vector", "name": f"{env_id} N={n} {mode} {threads} thread(s)",
        "env": env_id, "n_envs": n, "actions": mode, "threads": threads,
        "parallel": bool(sim.parallel and n >= jit.PARALLEL_MIN), "steps": steps,
        "steps_per_s": rate, "sim_s_per_wall_s": rate * sim.dt,
        "steps_per_cpu_s": n * steps / cpu, "cpu_s_per_wall_s": cpu / wall,
        "runs_steps_per_s": [n * steps / r[0] for r in runs],
    }
    if effects is not None:
        row["name"] += " effects on"
        row["effects"] = effects
    rows = [row]
    if record:
        k = n * steps / k_wall
        rows.append({
            "group": "kernel", "name": f"{env_id} kernel alone N={n} {mode} 2 threads",
            "env": env_id, "n_envs": n, "actions": mode, "threads": 2, "steps": steps,
            "steps_per_s": k, "sim_s_per_wall_s": k * sim.dt,
            "vector_env_share_of_kernel_rate": rate / k,
        })
    return rows


def vector_rows(budget: int) -> list[dict[str, Any]]:
    """Vector env rows (N, regime, threads), the kernel-alone rows at N = 256, the effects-on row.

    ``budget`` env steps per run (at least 10 vector steps); each row is the median of
    :data:`VECTOR_REPEATS` runs by rate, with the kernel alone timed inside that same run. The
    case :data:`EFFECTS_VECTOR` is also run with :func:`nominal_effects`, each of its runs right
    after one of the effects-off runs, :data:`REPEATS` runs of each.
    """
    from ehagym.physics import jit

    rows = []
    for env_id in IDS:
        for mode in ("tracking", "random"):
            for n in VECTOR_NS:
                steps = max(10, budget // n)
                for threads in THREADS:
                    key = (env_id, n, mode, threads)
                    record = n == 256 and threads == 2
                    effects = nominal_effects() if key == EFFECTS_VECTOR else None
                    off, on = [], []
                    for _ in range(VECTOR_REPEATS if effects is None else REPEATS):
                        off.append(_vector_run(env_id, n, mode, threads, steps, record))
                        if effects is not None:
                            on.append(_vector_run(env_id, n, mode, threads, steps, effects=effects))
                    rows += _vector_rows_of(key, steps, off, record)
                    if effects is not None:
                        rows += _vector_rows_of(key, steps, on, False, effects)
    jit.set_threads(None)
    return rows


# ---- the harness ---------------------------------------------------------------------------
def _evaluate_row(quick: bool) -> dict[str, Any]:
    """``ehagym evaluate`` (:data:`EVALUATE_ARGS`) in a fresh interpreter, timed from start to exit."""
    args = list(EVALUATE_ARGS)
    if quick:
        args[args.index("--episodes") + 1] = "10"
    with tempfile.TemporaryDirectory(prefix="ehagym-bench-eval-") as tmp:
        cmd = [sys.executable, "-m", "ehagym", "evaluate", *args, "--out", tmp, "--no-progress"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        data = json.loads((Path(tmp) / "summary.json").read_text())
    steps = sum(int(e["n_steps"]) for e in data["episodes"])
    return {"group": "harness", "name": "evaluate " + " ".join(args), "workload": "evaluate",
            "command": "ehagym evaluate " + " ".join(args), "episodes": len(data["episodes"]), "steps": steps,
            "wall_s": wall, "steps_per_s": steps / wall, "sim_s_per_wall_s": steps * 1e-3 / wall}


def _tune_row(quick: bool) -> dict[str, Any]:
    """A :data:`TUNE_TRIALS`-trial study of :data:`TUNE_PLANTS` training plants (default workers)."""
    from ehagym.evaluation.tuning.cli import run_study
    from ehagym.evaluation.tuning.objective import TuneSettings
    from ehagym.evaluation.tuning.plants import CORNERS

    n_trials = 2 if quick else TUNE_TRIALS
    settings = TuneSettings(n_random=TUNE_PLANTS - 1 - len(CORNERS), rescore_plants=1, top_k=1,
                            rescore_length=1.0)
    workers = os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="ehagym-bench-tune-") as tmp:
        rec = run_study("blf_dsc", "ideal", n_trials, 0, tmp, workers=workers, settings=settings,
                        progress=False)
    n_plants = len(rec["train_seeds"])
    steps = n_trials * n_plants * round(settings.episode_length / 1e-3)
    wall = float(rec["wall_time_trials_s"])
    return {"group": "harness", "name": f"tune blf_dsc ideal, {n_trials} trials x {n_plants} plants x "
            f"{settings.episode_length:g} s, {workers} workers", "workload": "tune", "trials": n_trials,
            "plants": n_plants, "workers": workers, "steps": steps, "wall_s": wall,
            "steps_per_s": steps / wall, "sim_s_per_wall_s": steps * 1e-3 / wall}


def harness_rows(rows: list[dict[str, Any]], quick: bool = False) -> list[dict[str, Any]]:
    """The evaluate and tune workloads, each with its ratio to this run's arm vector-env tracking row."""
    track = _find(rows, group="vector", env=IDS[0], n_envs=256, actions="tracking", threads=2, effects=None)
    out = [_evaluate_row(quick), _tune_row(quick)]
    for r in out:
        if track is not None:
            r["vector_env_rate"] = track["steps_per_s"]
            r["ratio_to_vector_env"] = r["steps_per_s"] / track["steps_per_s"]
    return out


# ---- compile time ----------------------------------------------------------------------------
_COMPILE_CODE = """
import time
t0 = time.perf_counter()
import gymnasium as gym
import numpy as np
import ehagym
for env_id in ("ehagym/HydraulicArm-v0", "ehagym/EHA-v0"):
    env = gym.make(env_id)
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape, np.float32))
    venv = gym.make_vec(env_id, num_envs=64, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    venv.step(np.zeros(venv.action_space.shape, np.float32))
print(time.perf_counter() - t0)
"""


def compile_rows() -> list[dict[str, Any]]:
    """Cold (empty numba cache) and warm (its cache) start of a fresh interpreter, wall seconds."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="ehagym-bench-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for kind in ("cold", "warm"):
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-c", _COMPILE_CODE], env=env, capture_output=True,
                                 text=True, timeout=1800, check=True)
            rows.append({"group": "compile", "name": f"{kind} start", "kind": kind,
                         "process_wall_s": time.perf_counter() - t0,
                         "import_and_first_steps_s": float(res.stdout.strip().splitlines()[-1])})
    return rows


# ---- rows from other packages -------------------------------------------------------------------
def entry_point_rows(quick: bool) -> list[dict[str, Any]]:
    """Rows of every entry point of :data:`ENTRY_POINT_GROUP` (an error becomes a row saying so)."""
    rows: list[dict[str, Any]] = []
    for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            fn: Callable[..., Any] = ep.load()
            kwargs = {"quick": quick} if "quick" in inspect.signature(fn).parameters else {}
            got = fn(**kwargs)
            if not isinstance(got, list) or not all(isinstance(r, dict) for r in got):
                raise TypeError(f"returned {type(got).__name__}, not a list of row dicts")
            for r in got:
                rows.append({"group": "entry point", "entry_point": ep.name, **r})
        except Exception as err:  # noqa: BLE001 - one failing plug-in must not lose the run
            rows.append({"group": "entry point", "entry_point": ep.name, "name": ep.name,
                         "error": f"{type(err).__name__}: {err}"})
    return rows


# ---- the run ---------------------------------------------------------------------------------
def main(quick: bool = False, compile_times: bool = True, entry_points: bool = True) -> dict[str, Any]:
    """Run the suite; return ``{"meta", "rows", "done_when"}`` (see the module docstring)."""
    meta = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "python": sys.version.split()[0], "machine": platform.machine(), "cpus": os.cpu_count(),
        "loadavg_start": [round(v, 1) for v in os.getloadavg()], "quick": quick,
        "peer": f"gym-electric-motor {PEER_VERSION} {PEER_ID}", "clock": "wall (time.perf_counter)",
    }
    rows = single_rows(1000 if quick else 4000, REPEATS)
    rows += vector_rows(4000 if quick else 40000)
    rows += harness_rows(rows, quick)
    if compile_times:
        rows += compile_rows()
    if entry_points:
        rows += entry_point_rows(quick)
    meta["loadavg_end"] = [round(v, 1) for v in os.getloadavg()]
    return {"meta": meta, "rows": rows, "done_when": done_when(rows)}


def _find(rows: list[dict[str, Any]], **match: Any) -> dict[str, Any] | None:
    """The first row whose fields equal ``match`` (an absent field counts as ``None``)."""
    return next((r for r in rows if all(r.get(k) == v for k, v in match.items())), None)


def _effects_pairs(rows: list[dict[str, Any]]) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """``(target name, effects-off row, effects-on row)`` of the single arm env and the vector case."""
    env, n, mode, threads = EFFECTS_VECTOR
    vector = {"group": "vector", "env": env, "n_envs": n, "actions": mode, "threads": threads}
    out = []
    for target, match in (("single_arm_effects_over_off", {"group": "single", "env": IDS[0]}),
                          ("vector256_effects_over_off", vector)):
        off = _find(rows, effects=None, **match)
        on = next((r for r in rows if r.get("effects") and all(r.get(k) == v for k, v in match.items())),
                  None)
        if off and on:
            out.append((target, off, on))
    return out


def done_when(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The speed targets, each ``{"value", "target", "held"}``.

    Single arm env >= 4x the peer; arm vector env N = 256 in tracking on 2 threads >= 30x the peer;
    the same with random actions >= 85 % of the plant kernel's own batched rate; the single arm env
    and the vector case :data:`EFFECTS_VECTOR` with every bench effect on >= :data:`EFFECTS_TARGET`
    of the same run's effects-off rate.
    """
    arm = IDS[0]
    peer = _find(rows, group="single", env=PEER_ID)
    single = _find(rows, group="single", env=arm, effects=None)
    track = _find(rows, group="vector", env=arm, n_envs=256, actions="tracking", threads=2, effects=None)
    rand = _find(rows, group="vector", env=arm, n_envs=256, actions="random", threads=2, effects=None)
    kern = _find(rows, group="kernel", env=arm, actions="random")
    out: dict[str, Any] = {}
    if peer and single:
        r = single["steps_per_s"] / peer["steps_per_s"]
        out["single_arm_over_peer"] = {"value": r, "target": 4.0, "held": r >= 4.0}
    if peer and track:
        r = track["steps_per_s"] / peer["steps_per_s"]
        out["vector256_tracking_2threads_over_peer"] = {"value": r, "target": 30.0, "held": r >= 30.0}
    if rand and kern:
        r = rand["steps_per_s"] / kern["steps_per_s"]
        out["vector256_random_2threads_over_kernel"] = {"value": r, "target": 0.85, "held": r >= 0.85}
    for workload, target in (("evaluate", 0.5), ("tune", 0.3)):
        h = _find(rows, group="harness", workload=workload)
        if h and "ratio_to_vector_env" in h:
            r = h["ratio_to_vector_env"]
            out[f"harness_{workload}_over_vector256_tracking"] = {"value": r, "target": target,
                                                                   "held": r >= target}
    for target, off, on in _effects_pairs(rows):
        r = on["steps_per_s"] / off["steps_per_s"]
        out[target] = {"value": r, "target": EFFECTS_TARGET, "held": r >= EFFECTS_TARGET}
    return out


# ---- markdown --------------------------------------------------------------------------------
def _n(x: float) -> str:
    return f"{x:,.0f}" if x >= 100 else f"{x:.3g}"


def markdown(result: dict[str, Any]) -> str:
    """Tables of a :func:`main` result (what ``--readme`` writes)."""
    m = result["meta"]
    rows = result["rows"]
    lines = [
        f"`ehagym bench` run: {m['date']}, {m['machine']}, {m['cpus']} cores, load average "
        f"{m['loadavg_start']} at start, {m['loadavg_end']} at end; {m['clock']}; peer: {m['peer']} "
        f"in the same run.{' (quick)' if m.get('quick') else ''}",
        "",
        "**Targets**",
        "",
        "| target | value | required | held |",
        "|---|---|---|---|",
    ]
    for k, v in result["done_when"].items():
        lines.append(f"| {k} | {v['value']:.3g} | {v['target']:g} | {'yes' if v['held'] else 'no'} |")
    lines += ["", "**Single env** (`gym.make`, default wrappers, uniform random actions, median of "
              f"{REPEATS} runs interleaved with the peer)", "",
              "| env | steps/s | simulated s / wall s | x peer | runs (steps/s) | steps per CPU s |",
              "|---|---|---|---|---|---|"]
    for r in rows:
        if r["group"] == "single":
            runs = " / ".join(_n(v) for v in r["runs_steps_per_s"])
            lines.append(f"| {r['name']} | {_n(r['steps_per_s'])} | {r['sim_s_per_wall_s']:.3g} | "
                         f"{r['ratio_to_peer']:.2f} | {runs} | {_n(r.get('steps_per_cpu_s', 0.0))} |")
    peer = _find(rows, group="single", env=PEER_ID)
    peer_rate = peer["steps_per_s"] if peer else float("nan")
    lines += ["", "**Vector env** (`gym.make_vec`, vector entry point; env steps/s, wall clock)", "",
              "| env | actions | threads | " + " | ".join(f"N = {n}" for n in VECTOR_NS)
              + " | N = 256 x peer |",
              "|---|---|---|" + "---|" * len(VECTOR_NS) + "---|"]
    for env_id in IDS:
        for mode in ("tracking", "random"):
            for th in THREADS:
                cells = []
                for n in VECTOR_NS:
                    r = _find(rows, group="vector", env=env_id, n_envs=n, actions=mode, threads=th,
                              effects=None)
                    cells.append(_n(r["steps_per_s"]) if r else "-")
                r256 = _find(rows, group="vector", env=env_id, n_envs=256, actions=mode, threads=th,
                             effects=None)
                ratio = f"{r256['steps_per_s'] / peer_rate:.1f}" if r256 else "-"
                lines.append(f"| {env_id} | {mode} | {th} | " + " | ".join(cells) + f" | {ratio} |")
    lines += ["", "**Kernel alone** (the plant kernel on the inputs recorded from the vector env, N = 256, "
              "2 threads, interleaved with it)", "",
              "| env | actions | env steps/s | simulated s / wall s | vector env / kernel |",
              "|---|---|---|---|---|"]
    for r in rows:
        if r["group"] == "kernel":
            lines.append(f"| {r['env']} | {r['actions']} | {_n(r['steps_per_s'])} | "
                         f"{r['sim_s_per_wall_s']:.3g} | {r['vector_env_share_of_kernel_rate']:.2f} |")
    pairs = _effects_pairs(rows)
    if pairs:
        fx = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
                       for k, v in pairs[0][2]["effects"].items())
        lines += ["", f"**Bench effects** (every effect on at its nominal value: {fx}; against the same "
                  "run's effects-off row)", "",
                  "| row | effects off steps/s | effects on steps/s | on / off |", "|---|---|---|---|"]
        for _, off, on in pairs:
            lines.append(f"| {off['group']} {off['name']} | {_n(off['steps_per_s'])} | "
                         f"{_n(on['steps_per_s'])} | {on['steps_per_s'] / off['steps_per_s']:.2f} |")
    harness = [r for r in rows if r["group"] == "harness"]
    if harness:
        lines += ["", "**Harness** (the evaluate command as a user runs it, fresh interpreter, default "
                  "workers; a tuning study's trials; ratio to the arm vector env N = 256 tracking, 2 "
                  "threads, "
                  "this run)", "", "| workload | env steps | wall [s] | env steps/s | / vector env |",
                  "|---|---|---|---|---|"]
        for r in harness:
            ratio = f"{r['ratio_to_vector_env']:.2f}" if "ratio_to_vector_env" in r else "-"
            lines.append(f"| {r['name']} | {r['steps']:,} | {r['wall_s']:.1f} | {_n(r['steps_per_s'])} | "
                         f"{ratio} |")
    comp = [r for r in rows if r["group"] == "compile"]
    if comp:
        lines += ["", "**Start-up** (fresh interpreter: import, both envs single and vector N = 64, one step "
                  "each)", "", "| numba cache | import + first steps [s] | process [s] |", "|---|---|---|"]
        for r in comp:
            lines.append(f"| {r['kind']} | {r['import_and_first_steps_s']:.1f} | {r['process_wall_s']:.1f} |")
    ext = [r for r in rows if r["group"] == "entry point"]
    if ext:
        lines += ["", f"**Rows from `{ENTRY_POINT_GROUP}` entry points**", "",
                  "| entry point | row | steps/s | simulated s / wall s | note |", "|---|---|---|---|---|"]
        for r in ext:
            sps = r.get("steps_per_s")
            sim = r.get("sim_s_per_wall_s")
            note = r.get("error") or r.get("note", "")
            lines.append(f"| {r['entry_point']} | {r.get('name', '')} | {_n(sps) if sps else '-'} | "
                         f"{f'{sim:.3g}' if sim else '-'} | {note} |")
    return "\n".join(lines)


def write_readme(path: Path, result: dict[str, Any]) -> None:
    """Replace the bench section of ``path`` (between :data:`BEGIN` and :data:`END`; appended if absent)."""
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    if BEGIN not in text:
        text = text.rstrip("\n") + f"\n\n## `ehagym bench`\n\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1] if END in rest else "\n"
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(f"{head}{BEGIN}\n{markdown(result)}\n{END}{tail}")
    tmp.replace(path)


# ---- command ---------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``ehagym bench``."""
    p.add_argument("--quick", action="store_true", help="shorter runs")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON to this file")
    p.add_argument("--readme", type=Path, default=None,
                   help="rewrite the bench section of this Markdown file (e.g. benchmarks/README.md)")
    p.add_argument("--from-json", type=Path, default=None,
                   help="do not measure: render --readme from a JSON file written by --out")
    p.add_argument("--no-compile", action="store_true", help="skip the cold / warm start rows")
    p.add_argument("--no-entry-points", action="store_true", help=f"skip the {ENTRY_POINT_GROUP} rows")


def run(args: argparse.Namespace) -> int:
    """Run ``ehagym bench``: print the JSON (and write ``--out``, ``--readme``)."""
    if args.from_json is not None:
        result = json.loads(args.from_json.read_text())
    else:
        result = main(args.quick, compile_times=not args.no_compile, entry_points=not args.no_entry_points)
    text = json.dumps(result, indent=1)
    if args.out is not None and args.from_json is None:
        tmp = args.out.with_suffix(args.out.suffix + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(args.out)
    if args.readme is not None:
        write_readme(args.readme, result)
    print(text)
    return 0
