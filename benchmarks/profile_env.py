"""Line-level cost of one ``env.step`` of a single env (prints JSON): where the Python time goes.

A ``sys.settrace`` line timer attributes the time between consecutive trace events to the line
that ran before (exclusive time), for the frames of ``ehagym/`` and ``agents/`` only (numpy and
numba internals are charged to the calling line). Tracing adds a roughly constant cost per
executed line; ``trace_overhead_us`` (the time of an empty traced line, measured here) is
subtracted from every line. Absolute numbers
are therefore approximate, the ranking is what matters; ``cProfile`` numbers are in ``envs.py``.

Usage: ``python benchmarks/profile_env.py [--env ID] [--backend B] [--steps N]``.
"""

from __future__ import annotations

import argparse
import json
import linecache
import sys
import time
from collections import defaultdict
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ehagym  # noqa: E402,F401

WATCH = (str(ROOT / "ehagym"), str(ROOT / "agents"))


def _tracer(acc: dict, counts: dict):
    """Exclusive time per line: the time between two trace events goes to the line running before."""
    state = {"key": None, "t": 0.0}

    def charge(key) -> None:
        now = time.perf_counter()
        if state["key"] is not None:
            acc[state["key"]] += now - state["t"]
        state["key"] = key
        state["t"] = time.perf_counter()

    def local(frame, event, arg):
        if event == "line":
            key = (frame.f_code.co_filename, frame.f_lineno)
            counts[key] += 1
            charge(key)
        elif event == "return":
            back = frame.f_back
            watched = back is not None and back.f_code.co_filename.startswith(WATCH)
            charge((back.f_code.co_filename, back.f_lineno) if watched else None)
        return local

    def glob(frame, event, arg):
        if frame.f_code.co_filename.startswith(WATCH):
            charge((frame.f_code.co_filename, frame.f_lineno))
            return local
        return None
    return glob


def _overhead(n: int = 20000) -> float:
    acc: dict = defaultdict(float)
    counts: dict = defaultdict(int)

    def empty() -> None:
        for _ in range(n):
            pass
    empty.__code__ = empty.__code__.replace(co_filename=str(ROOT / "ehagym" / "_probe.py"))
    sys.settrace(_tracer(acc, counts))
    empty()
    sys.settrace(None)
    tot = sum(acc.values())
    cnt = sum(counts.values())
    return tot / max(cnt, 1)


def main(env_id: str = "ehagym/HydraulicArm-v0", backend: str = "auto", steps: int = 300) -> dict:
    env = gym.make(env_id, backend=backend)
    env.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (steps,) + env.action_space.shape).astype(np.float32)
    env.step(acts[0])
    t0 = time.process_time()
    for a in acts:
        env.step(a)
    plain_us = (time.process_time() - t0) / steps * 1e6
    ovh = _overhead()
    acc: dict = defaultdict(float)
    counts: dict = defaultdict(int)
    sys.settrace(_tracer(acc, counts))
    for a in acts:
        env.step(a)
    sys.settrace(None)
    env.close()
    rows = []
    acc.pop(None, None)
    for (file, line), t in acc.items():
        n = counts[(file, line)]
        net = max(0.0, t - n * ovh)
        rows.append({"where": f"{Path(file).relative_to(ROOT)}:{line}",
                     "code": linecache.getline(file, line).strip(),
                     "us_per_step": net / steps * 1e6, "hits_per_step": n / steps})
    rows.sort(key=lambda r: -r["us_per_step"])
    total = sum(r["us_per_step"] for r in rows)
    return {"env": env_id, "backend": env.unwrapped.backend, "untraced_us_per_step": plain_us,
            "traced_net_us_per_step": total, "trace_overhead_us": ovh * 1e6, "lines": rows[:40]}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="ehagym/HydraulicArm-v0")
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--steps", type=int, default=300)
    a = ap.parse_args()
    print(json.dumps(main(a.env, a.backend, a.steps), indent=1))
