"""Benchmark rows of the controllers and of the residual VecEnv (entry-point group ``ehagym.bench_rows``).

:func:`rows` measures, on randomized ``ehagym/HydraulicArm-v0`` tracking:

* ``controllers``: each compiled law alone (the registered laws, :func:`ehagym.registry.laws`:
  PI, QLF-DOB, BLF-DSC), microseconds per arm step
  (both actuators) for one env (``predict`` on one observation, logging off and on) and per env
  of a batch of 256 (``predict`` on ``(256, 24)``), replaying observations recorded in closed loop;
  beside them the plant's own cost (``env.step`` of the single env, and per env of a 256-env
  vector env step) on the same tracking runs;
* ``residual_vecenv``: :func:`agents.residual.make_vec_env` with BLF-DSC as the base and 64 envs,
  ``batched=True`` against ``batched=False``, env steps per second (zero residual: the transitions
  are the same in both, ``tests/test_residual_vec.py``) and their ratio.

Times are per CPU second of this process (``time.process_time``: what a quiet core gives on a
shared machine) and per wall-clock second (``*_wall``). ``python -m agents.bench [--quick]`` prints
the rows as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from typing import Any

import numpy as np

__all__ = ["controller_rows", "rows", "vecenv_rows"]

ENV_ID = "ehagym/HydraulicArm-v0"


def _clock() -> tuple[float, float]:
    return time.process_time(), time.perf_counter()


def _since(t0: tuple[float, float]) -> tuple[float, float]:
    c, w = _clock()
    return c - t0[0], w - t0[1]


def _meta() -> dict[str, Any]:
    return {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "loadavg": [round(v, 2) for v in os.getloadavg()]}


def _record_single(name: str, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Observations and actions of ``steps`` closed-loop arm steps, and the env.step cost (cpu, wall) [us]."""
    import gymnasium as gym

    import ehagym  # noqa: F401
    from agents.base import make_controller

    env = gym.make(ENV_ID, randomize=True, episode_length=max(steps * 1e-3, 0.01))
    obs, _ = env.reset(seed=seed)
    ctrl = make_controller(name, env, log_signals=False)
    obs_l, act_l = [], []
    for _ in range(steps):
        u, _ = ctrl.predict(obs)
        obs_l.append(obs)
        act_l.append(u)
        obs, _, term, trunc, _ = env.step(u)
        if term or trunc:
            obs, _ = env.reset()
            ctrl.reset()
    acts = np.stack(act_l)
    # the plant alone: the same actions replayed on the same episode
    env.reset(seed=seed)
    t0 = _clock()
    for u in acts:
        _, _, term, trunc, _ = env.step(u)
        if term or trunc:
            env.reset()
    cpu, wall = _since(t0)
    return np.stack(obs_l), acts, cpu / steps * 1e6, wall / steps * 1e6


def _record_batch(name: str, n_envs: int, steps: int, seed: int) -> tuple[np.ndarray, float, float]:
    """Observation batches ``(steps, n_envs, 24)`` in closed loop, and the vector step cost per env [us]."""
    import gymnasium as gym

    import ehagym  # noqa: F401
    from agents.base import make_controller

    vec = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", randomize=True)
    obs, _ = vec.reset(seed=seed)
    ctrl = make_controller(name, vec, log_signals=False)
    out = []
    cpu = wall = 0.0
    for _ in range(steps):
        u, _ = ctrl.predict(obs)
        out.append(obs)
        t0 = _clock()
        obs, _, _, _, _ = vec.step(u)
        c, w = _since(t0)
        cpu, wall = cpu + c, wall + w
    vec.close()
    return np.stack(out), cpu / (steps * n_envs) * 1e6, wall / (steps * n_envs) * 1e6


def _time_single(name: str, obs: np.ndarray, log: bool, repeats: int) -> tuple[float, float]:
    import gymnasium as gym

    import ehagym  # noqa: F401
    from agents.base import make_controller

    ctrl = make_controller(name, gym.make(ENV_ID, randomize=True), log_signals=log)
    best_c, best_w = _best_of(ctrl, obs, repeats)
    return best_c / len(obs) * 1e6, best_w / len(obs) * 1e6


def _best_of(ctrl: Any, obs: np.ndarray, repeats: int) -> tuple[float, float]:
    """Best CPU and wall seconds of ``repeats`` passes of ``ctrl.predict`` over ``obs`` (each from a reset).

    The controller is called once first, so it is compiled (or loaded from the cache) before timing.
    """
    ctrl.predict(obs[0])
    best_c = best_w = float("inf")
    for _ in range(repeats):
        ctrl.reset()
        t0 = _clock()
        for o in obs:
            ctrl.predict(o)
        c, w = _since(t0)
        best_c, best_w = min(best_c, c), min(best_w, w)
    return best_c, best_w


def _time_batch(name: str, obs: np.ndarray, repeats: int) -> tuple[float, float]:
    import gymnasium as gym

    import ehagym  # noqa: F401
    from agents.base import make_controller

    ctrl = make_controller(name, gym.make(ENV_ID, randomize=True), log_signals=False)
    n = obs.shape[0] * obs.shape[1]
    best_c, best_w = _best_of(ctrl, obs, repeats)
    return best_c / n * 1e6, best_w / n * 1e6


def controller_rows(quick: bool = False) -> list[dict[str, Any]]:
    """Rows of the controllers alone and of the plant they control (module docstring)."""
    steps, bsteps, batch, rep = (300, 10, 256, 2) if quick else (3000, 60, 256, 3)
    out: list[dict[str, Any]] = []
    plant_single = plant_batch = None
    from ehagym import registry

    for name in registry.laws():  # the laws timed (each stands for its variants: the same kernel)
        obs, _, p_cpu, p_wall = _record_single(name, steps, seed=100_000)
        if name == "blf_dsc":
            plant_single = (p_cpu, p_wall)
        s_cpu, s_wall = _time_single(name, obs, log=False, repeats=rep)
        l_cpu, l_wall = _time_single(name, obs, log=True, repeats=rep)
        bobs, b_cpu_env, b_wall_env = _record_batch(name, batch, bsteps, seed=100_000)
        if name == "blf_dsc":
            plant_batch = (b_cpu_env, b_wall_env)
        c_cpu, c_wall = _time_batch(name, bobs, repeats=rep)
        common = {"group": "controllers", "controller": name, "env": ENV_ID, "unit": "us per arm step"}
        out += [
            {**common, "name": f"{name} single", "batch": 1, "log_signals": False, "value": s_cpu,
             "value_wall": s_wall, "steps": len(obs)},
            {**common, "name": f"{name} single, logging", "batch": 1, "log_signals": True, "value": l_cpu,
             "value_wall": l_wall, "steps": len(obs)},
            {**common, "name": f"{name} per env of a batch of {batch}", "batch": batch, "log_signals": False,
             "value": c_cpu, "value_wall": c_wall, "steps": bobs.shape[0]},
        ]
    common = {"group": "controllers", "controller": None, "env": ENV_ID, "unit": "us per arm step",
              "note": "the plant: env.step in tracking (BLF-DSC's actions replayed)"}
    out += [
        {**common, "name": "plant single (env.step)", "batch": 1, "value": plant_single[0],
         "value_wall": plant_single[1], "steps": steps},
        {**common, "name": f"plant per env of a vector step of {batch}", "batch": batch,
         "value": plant_batch[0], "value_wall": plant_batch[1], "steps": bsteps},
    ]
    return out


def vecenv_rows(quick: bool = False, n_envs: int = 64, base: str = "blf_dsc") -> list[dict[str, Any]]:
    """Rows of the residual VecEnv, batched and not (module docstring)."""
    from agents.residual.vec import make_vec_env

    decisions, repeats = (4, 1) if quick else (20, 3)
    kw = {"randomize": True, "episode_length": 4.0}
    venvs = {}
    for batched in (True, False):
        venv = make_vec_env(ENV_ID, n_envs, base=base, seed=100_000, env_kwargs=kw, batched=batched,
                            seeds=range(100_000, 1_100_000))
        venv.reset()
        venvs[batched] = venv
    n_hold = int(venvs[True].get_attr("n_hold")[0])
    a = np.zeros((n_envs, venvs[True].action_space.shape[0]), np.float32)
    for venv in venvs.values():
        venv.step(a)  # compiled and warm
    best = {True: [float("inf"), float("inf")], False: [float("inf"), float("inf")]}
    for _ in range(repeats):  # the two interleaved, the best of the repeats (a shared machine)
        for batched, venv in venvs.items():
            t0 = _clock()
            for _ in range(decisions):
                venv.step(a)
            cpu, wall = _since(t0)
            best[batched] = [min(best[batched][0], cpu), min(best[batched][1], wall)]
    for venv in venvs.values():
        venv.close()
    n_steps = decisions * n_hold * n_envs
    res: dict[bool, tuple[float, float, int]] = {b: (c, w, n_steps) for b, (c, w) in best.items()}
    out = []
    for batched in (True, False):
        cpu, wall, n = res[batched]
        out.append({"group": "residual_vecenv", "name": f"make_vec_env {base} x{n_envs} batched={batched}",
                    "base": base, "n_envs": n_envs, "batched": batched, "unit": "env steps/s",
                    "value": n / cpu,
                    "value_wall": n / wall, "env_steps": n})
    (c1, w1, n1), (c0, w0, n0) = res[True], res[False]
    out.append({"group": "residual_vecenv", "name": f"make_vec_env {base} x{n_envs} speed-up batched/not",
                "base": base, "n_envs": n_envs, "unit": "ratio", "value": (n1 / c1) / (n0 / c0),
                "value_wall": (n1 / w1) / (n0 / w0)})
    return out


def rows(quick: bool = False) -> list[dict[str, Any]]:
    """Every row of this module (registered under the entry-point group ``ehagym.bench_rows``)."""
    meta = _meta()
    out = controller_rows(quick) + vecenv_rows(quick)
    for r in out:
        r["quick"] = quick
        r.setdefault("meta", meta)
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.bench [--quick]``: print the rows as JSON."""
    p = argparse.ArgumentParser(prog="python -m agents.bench", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="shorter runs")
    args = p.parse_args(argv)
    # numba's OpenMP workers would spin between the batched physics calls and count as this
    # process's CPU time (as the ehagym command, set before the OpenMP runtime starts)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    print(json.dumps(rows(quick=args.quick), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
