"""Environment throughput through ``gym.make`` / ``gym.make_vec`` with default wrappers (prints JSON).

Measures, for ``ehagym/EHA-v0`` and ``ehagym/HydraulicArm-v0`` at 1 kHz control:

* single env (``gym.make``, default wrappers: order enforcing, passive checker, time limit) steps/s
  and simulated seconds per wall second, under seeded uniform random
  actions (what RL exploration feeds the plant: the valve saturates often, the stiff regime);
* the same with BLF-DSC in the loop (``agents.make_controller("blf_dsc", env)``), with the
  controller's own share timed separately;
* vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``) with N = 1, 16, 256,
  1024: total env steps/s;
* ``reset`` cost (single and vector), memory per env (tracemalloc of a 1024-env vector env);
* a cProfile of the single-env step (where the time goes).

Rates are per CPU (process) second, which is what a quiet core delivers (the development box is
shared and oversubscribed), each the best of three runs (the numpy backend's single env: one);
``*_wall_*`` fields give wall-clock rates. The vector env's rates use
the process time of all threads, i.e. they are per core: multiply by the cores used for the
machine's total. The default integrator is the validated one (``integrator="adaptive"``: RODAS4 at
``integrate.DEFAULT_TOL``, the compiled kernels).

Usage: ``python benchmarks/envs.py [--quick]``.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import io
import json
import os
import pstats
import sys
import time
import tracemalloc
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ehagym  # noqa: E402,F401

IDS = ("ehagym/EHA-v0", "ehagym/HydraulicArm-v0")


def _actions(n_steps: int, shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n_steps,) + shape).astype(np.float32)


def single_env(env_id: str, backend: str, n_steps: int, repeats: int = 3) -> dict:
    env = gym.make(env_id, backend=backend)
    obs, _ = env.reset(seed=0)
    acts = _actions(n_steps, env.action_space.shape)
    env.step(acts[0])  # compile / warm caches
    best = best_wall = float("inf")
    resets = 0
    for _ in range(repeats):
        env.reset(seed=0)
        t0, c0 = time.perf_counter(), time.process_time()
        for a in acts:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                resets += 1
                env.reset()
        best = min(best, time.process_time() - c0)
        best_wall = min(best_wall, time.perf_counter() - t0)
    dt = env.unwrapped.dt
    env.close()
    return {"steps_per_s": n_steps / best, "sim_s_per_wall_s": n_steps * dt / best,
            "us_per_step": best / n_steps * 1e6, "steps_per_wall_s": n_steps / best_wall,
            "n_steps": n_steps, "episode_ends": resets,
            "backend": env.unwrapped.backend, "policy": "uniform random actions"}


def with_controller(env_id: str, backend: str, n_steps: int, name: str = "blf_dsc", repeats: int = 3) -> dict:
    import agents

    env = gym.make(env_id, backend=backend)
    ctrl = agents.make_controller(name, env)
    obs, _ = env.reset(seed=0)
    ctrl.reset()
    # warm-up
    a, _ = ctrl.predict(obs)
    env.step(a)
    best = (float("inf"), 0.0, 0)
    for _ in range(repeats):
        obs, _ = env.reset(seed=0)
        ctrl.reset()
        t_ctrl = 0.0
        ends = 0
        t0 = time.process_time()
        for _ in range(n_steps):
            c0 = time.process_time()
            a, _ = ctrl.predict(obs)
            t_ctrl += time.process_time() - c0
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                ends += 1
                obs, _ = env.reset()
                ctrl.reset()
        best = min(best, (time.process_time() - t0, t_ctrl, ends))
    total, t_ctrl, ends = best
    dt = env.unwrapped.dt
    env.close()
    return {"controller": name, "steps_per_s": n_steps / total, "sim_s_per_wall_s": n_steps * dt / total,
            "us_per_step_total": total / n_steps * 1e6, "us_per_step_controller": t_ctrl / n_steps * 1e6,
            "us_per_step_env": (total - t_ctrl) / n_steps * 1e6, "episode_ends": ends, "n_steps": n_steps}


def vector_env(env_id: str, backend: str, n_envs: int, env_steps: int, min_steps: int = 20,
               repeats: int = 3) -> dict:
    env = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", backend=backend)
    env.reset(seed=0)
    n_steps = max(min_steps, env_steps // n_envs)
    acts = _actions(n_steps, env.action_space.shape)
    env.step(acts[0])
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for a in acts:
            env.step(a)
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    env.close()
    return {"num_envs": n_envs, "env_steps_per_s": n_envs * n_steps / cpu,
            "env_steps_per_wall_s": n_envs * n_steps / wall,
            "sim_s_per_wall_s": n_envs * n_steps * 1e-3 / cpu, "us_per_batch_step": cpu / n_steps * 1e6,
            "n_steps": n_steps}


def _best_reset(env, seeds, repeats: int) -> float:
    """Seconds of CPU per ``reset`` (best of ``repeats`` passes over ``seeds``)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for s in seeds:
            env.reset(seed=s)
        best = min(best, time.process_time() - t0)
    return best / len(seeds)


def reset_cost(env_id: str, backend: str, n: int = 200, repeats: int = 3) -> dict:
    env = gym.make(env_id, backend=backend)
    env.reset(seed=0)
    plain = _best_reset(env, range(n), repeats)
    env.close()
    env = gym.make(env_id, backend=backend, randomize=True)
    env.reset(seed=0)
    rand = _best_reset(env, range(n), repeats)
    env.close()
    venv = gym.make_vec(env_id, num_envs=256, vectorization_mode="vector_entry_point", backend=backend)
    venv.reset(seed=0)
    vec = _best_reset(venv, range(5), repeats)
    venv.close()
    return {"single_reset_us": plain * 1e6, "single_reset_randomized_us": rand * 1e6,
            "vector256_reset_ms": vec * 1e3, "vector256_reset_us_per_env": vec / 256 * 1e6}


def memory_per_env(env_id: str, backend: str, n: int = 1024) -> dict:
    gc.collect()
    tracemalloc.start()
    env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", backend=backend)
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    env.close()
    gc.collect()
    tracemalloc.start()
    single = gym.make(env_id, backend=backend)
    single.reset(seed=0)
    single.step(np.zeros(single.action_space.shape, dtype=np.float32))
    cur1, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    single.close()
    return {"vector_bytes_per_env": cur / n, "vector_peak_bytes_per_env": peak / n,
            "single_env_bytes": cur1, "num_envs": n}


def profile_single(env_id: str, backend: str, n_steps: int, top: int = 18) -> list[dict]:
    env = gym.make(env_id, backend=backend)
    env.reset(seed=0)
    acts = _actions(n_steps, env.action_space.shape)
    env.step(acts[0])
    pr = cProfile.Profile()
    pr.enable()
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    pr.disable()
    env.close()
    st = pstats.Stats(pr, stream=io.StringIO())
    rows = []
    for (file, line, fn), (_cc, nc, tt, ct, _) in st.stats.items():
        rows.append({"function": f"{Path(file).name}:{line}({fn})", "calls_per_step": nc / n_steps,
                     "tottime_us_per_step": tt / n_steps * 1e6, "cumtime_us_per_step": ct / n_steps * 1e6})
    rows.sort(key=lambda r: -r["tottime_us_per_step"])
    return rows[:top]


def main(quick: bool = False) -> dict:
    import numba

    from ehagym.physics import integrate

    backends = ["numba"]  # the compiled kernels are the only physics path
    n_single = 2000 if quick else 10000
    n_vec = 100_000 if quick else 400_000
    out: dict = {"cpu_count": os.cpu_count(), "loadavg_start": os.getloadavg(), "envs": {}}
    out["numba_threads"] = numba.get_num_threads()
    out["rodas4_tol"] = integrate.DEFAULT_TOL
    for env_id in IDS:
        r: dict = {}
        for b in backends:
            # the numpy reference path is ~100x slower under random actions (explicit adaptive steps
            # in the stiff regime): far fewer steps keep the run short
            scale = 1 if b == "numba" else 20
            rb: dict = {"single": single_env(env_id, b, n_single // scale, repeats=3 if b == "numba" else 1)}
            sps = rb["single"]["steps_per_s"]
            print(f"{env_id} {b} single: {sps:.0f} steps/s", file=sys.stderr, flush=True)
            try:
                rb["blf_dsc"] = with_controller(env_id, b, n_single // scale)
            except Exception as err:  # controller not available / failed: record why
                rb["blf_dsc"] = {"skipped": f"{type(err).__name__}: {err}"}
            rb["vector"] = [vector_env(env_id, b, n, n_vec // (scale * 10 if b == "numpy" else 1),
                                       min_steps=20 if b == "numba" else 5) for n in (1, 16, 256, 1024)]
            print(f"{env_id} {b} vector: " + ", ".join(f"{v['num_envs']}: {v['env_steps_per_s']:.0f}"
                                                       for v in rb["vector"]), file=sys.stderr, flush=True)
            rb["reset"] = reset_cost(env_id, b, 50 if quick or b == "numpy" else 200)
            rb["memory"] = memory_per_env(env_id, b)
            rb["profile_single_step"] = profile_single(env_id, b, max(200, n_single // (5 * scale)))
            r[b] = rb
        out["envs"][env_id] = r
    out["loadavg_end"] = os.getloadavg()
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    print(json.dumps(main(args.quick), indent=1))
