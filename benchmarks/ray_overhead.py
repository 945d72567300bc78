"""Per-episode overhead of the evaluation runner's Ray backend (prints JSON).

Runs ``ehagym.evaluation.runner.evaluate`` with the PI controller on ``n`` very short episodes
(``episode_length`` 0.05 s, 50 control steps) three ways: in this process (``workers=1``), on local
worker processes, and on a local Ray instance (started once and warmed up by a first run, so the
figure excludes ``ray.init``). The overhead per episode is the difference of the wall time per
episode against the in-process run, times the number of episodes running at once
(``min(n, cpus)``): what scheduling, pickling and the worker's own env/controller construction add
to each episode. Skipped with a note when ray (extra ``ray``) or the runner is missing.

Usage: ``python benchmarks/ray_overhead.py [--episodes N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(n: int = 16) -> dict:
    try:
        import ray

        from ehagym.evaluation.runner import evaluate
    except ImportError as err:
        return {"skipped": f"{type(err).__name__}: {err}"}
    kw = {"env_kwargs": {"episode_length": 0.05}, "progress": False}
    env_id = "ehagym/EHA-v0"
    cpus = os.cpu_count() or 1
    out: dict = {"episodes": n, "episode_steps": 50, "cpus": cpus, "loadavg_start": os.getloadavg()}
    evaluate(["pi"], env_id, range(2), workers=1, **kw)  # warm imports and numba caches
    t0 = time.perf_counter()
    evaluate(["pi"], env_id, range(n), workers=1, **kw)
    t_in = time.perf_counter() - t0
    t0 = time.perf_counter()
    evaluate(["pi"], env_id, range(n), workers=cpus, **kw)
    t_proc = time.perf_counter() - t0
    t0 = time.perf_counter()
    ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
    t_init = time.perf_counter() - t0
    try:
        evaluate(["pi"], env_id, range(cpus), backend="ray", **kw)  # warm the workers
        t0 = time.perf_counter()
        evaluate(["pi"], env_id, range(n), backend="ray", **kw)
        t_ray = time.perf_counter() - t0
    finally:
        ray.shutdown()
    par = min(n, cpus)
    out.update({
        "in_process_s_per_episode": t_in / n,
        "local_processes_s_per_episode": t_proc / n,
        "ray_s_per_episode": t_ray / n,
        "ray_init_s": t_init,
        "ray_overhead_s_per_episode": max(0.0, t_ray / n * par - t_in / n),
        "local_processes_overhead_s_per_episode": max(0.0, t_proc / n * par - t_in / n),
        "loadavg_end": os.getloadavg(),
    })
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=16)
    print(json.dumps(main(ap.parse_args().episodes), indent=1))
