"""Speed of an earlier revision of ehagym against this checkout, both in one process, block by block.

``python benchmarks/compare_in_process.py REV [--blocks 40] [--units U1;U2] [--out FILE]``

``REV`` (a git revision of this repository) is exported with ``git archive`` into a temporary
folder and imported as the package ``ehagym_rev``: every ``ehagym`` in its sources becomes
``ehagym_rev`` (its env ids ``ehagym_rev/EHA-v0``, ``ehagym_rev/HydraulicArm-v0``), so that both
revisions live in this interpreter, each with its own compiled kernels (numba's cache of the
export is its own). Each speed row of ``ehagym bench`` (the single envs under random actions; the
vector envs at N = 1, 16, 256, 1024, tracking and random actions, 1 and 2 threads; the plant
kernel alone at N = 256 on 2 threads, on the inputs each side's own vector env integrated) is
then timed
as ``--blocks`` pairs of blocks: a block of about 10 ms of env steps of one revision, then the
same steps of the other (the one going first alternating), both from the same seeds, so that both
integrate the same episodes (the trajectories are the same bit for bit) and every pair of
measurements is milliseconds apart: a slow spell of the shared machine falls on both sides of a
pair. The JSON (printed, and written to ``--out``) gives per row the median over the pairs of the
rate ratio (this checkout / ``REV``, per wall second and per CPU second of the process), the
ratio of the two sides' median rates, the range of the middle half of the paired ratios, and the
rows whose median paired ratio is within 5 % of 1.

This is :mod:`benchmarks.compare_checkouts` without the processes: there each unit runs in one
process per checkout, seconds apart; here the two sides of a pair share the process, its
allocator, its thread pool and its caches' state, and are milliseconds apart.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

#: Vector env sizes timed (as ``ehagym bench``).
NS = (1, 16, 256, 1024)
#: Env steps of one block (about 10 ms of the arm's tracking on one thread).
BLOCK_ENV_STEPS = 1024
IDS = ("ehagym/HydraulicArm-v0", "ehagym/EHA-v0")


def export(rev: str, into: Path) -> str:
    """Write revision ``rev``'s package, renamed, into ``into/ehagym_rev``; return its commit.

    The repository's ``configs/`` goes in as the package's ``configs`` (as the wheel ships it).
    """
    commit = subprocess.run(["git", "rev-parse", rev], cwd=REPO, check=True, capture_output=True,
                            text=True).stdout.strip()
    tar = subprocess.run(["git", "archive", commit, "ehagym", "configs"], cwd=REPO, check=True,
                         capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=tar, check=True)
    (into / "ehagym").rename(into / "ehagym_rev")
    (into / "configs").rename(into / "ehagym_rev" / "configs")  # the wheel's ehagym.configs
    word = re.compile(r"\behagym\b")
    for f in (into / "ehagym_rev").rglob("*"):
        if f.suffix in (".py", ".yaml", ".json", ".toml", ".txt") and f.is_file():
            f.write_text(word.sub("ehagym_rev", f.read_text(encoding="utf-8")), encoding="utf-8")
    return commit


def _units(only: list[str] | None) -> list[dict[str, Any]]:
    units: list[dict[str, Any]] = [{"name": f"single {e}", "kind": "single", "env": e} for e in IDS]
    for env_id in IDS:
        for mode in ("tracking", "random"):
            for n in NS:
                for threads in (1, 2):
                    units.append({"name": f"vector {env_id} N={n} {mode} {threads} thread(s)",
                                  "kind": "vector", "env": env_id, "n": n, "mode": mode, "threads": threads})
    for env_id in IDS:
        for mode in ("tracking", "random"):
            units.append({"name": f"kernel {env_id} N=256 {mode} 2 threads", "kind": "kernel", "env": env_id,
                          "n": 256, "mode": mode, "threads": 2})
    if only is None:
        return units
    names = {u["name"]: u for u in units}
    unknown = [o for o in only if o not in names]
    if unknown:
        raise SystemExit(f"unknown units {unknown}; valid: {sorted(names)}")
    return [names[o] for o in only]


class _Side:
    """One revision's env of a unit, stepped block by block from the same seeds as the other side."""

    def __init__(self, unit: dict[str, Any], prefix: str, actions: Any) -> None:
        import importlib

        import gymnasium as gym

        env_id = unit["env"].replace("ehagym", prefix, 1)
        self.kind = unit["kind"]
        self.actions = actions
        if self.kind == "kernel":  # the plant kernel alone on the inputs its own vector env integrated
            bench = importlib.import_module(f"{prefix}.bench")
            physics = importlib.import_module(f"{prefix}.physics")
            venv = gym.make_vec(env_id, num_envs=unit["n"], vectorization_mode="vector_entry_point",
                                threads=unit["threads"])
            sim = venv.unwrapped._sim
            st = sim.stepper
            plant = "arm" if st.plant == "arm" else "eha"
            mod = importlib.import_module(f"{physics.__name__}.{plant}_kernels")
            self.kernel = mod.arm_step_batch if st.plant == "arm" else mod.eha_step_batch
            self.jit = importlib.import_module(f"{physics.__name__}.jit")
            obs, _ = venv.reset(seed=0)
            rng = np.random.default_rng(1)
            self.rec = []
            for _ in range(max(1, BLOCK_ENV_STEPS // unit["n"]) * 4):
                x = sim.x.copy()
                obs, _, _, _, info = venv.step(actions(venv, obs, unit["mode"], rng))
                self.rec.append(bench._kernel_inputs(st.plant, x, info))
            self.args = (st._packed, st.dt, st.n_sub, st.tol)  # packed once the env has been reset
            venv.close()
            self.env = None
            self.k = 0
            self.per_block = max(1, BLOCK_ENV_STEPS // unit["n"])
            self.n = unit["n"]
        elif self.kind == "single":
            self.env = gym.make(env_id)
            space = self.env.action_space
            rng = np.random.default_rng(0)
            self.acts = rng.uniform(space.low, space.high, (100_000,) + space.shape).astype(space.dtype)
            self.k = 0
            self.env.reset(seed=0)
            self.per_block = 200
        else:
            self.env = gym.make_vec(env_id, num_envs=unit["n"], vectorization_mode="vector_entry_point",
                                    threads=unit["threads"])
            self.mode = unit["mode"]
            self.rng = np.random.default_rng(1)
            self.obs, _ = self.env.reset(seed=0)
            self.per_block = max(1, BLOCK_ENV_STEPS // unit["n"])
        self.block()  # warm-up: compile or load the kernels, fill the caches, start the thread pool

    def block(self) -> tuple[float, float, int]:
        """Wall and CPU seconds of one block's steps (the actions' own arithmetic not timed), env steps."""
        wall = cpu = 0.0
        if self.kind == "kernel":
            self.jit.set_threads(2)
            c0 = time.process_time()
            t0 = time.perf_counter()
            for _ in range(self.per_block):
                x, u, load = self.rec[self.k % len(self.rec)]
                self.k += 1
                self.kernel(x, u, load, *self.args, parallel=True)
            return time.perf_counter() - t0, time.process_time() - c0, self.per_block * self.n
        if self.kind == "single":
            step, reset = self.env.step, self.env.reset
            c0 = time.process_time()
            t0 = time.perf_counter()
            for _ in range(self.per_block):
                out = step(self.acts[self.k % len(self.acts)])
                self.k += 1
                if out[2] or out[3]:
                    reset()
            return time.perf_counter() - t0, time.process_time() - c0, self.per_block
        for _ in range(self.per_block):
            a = self.actions(self.env, self.obs, self.mode, self.rng)
            c0 = time.process_time()
            t0 = time.perf_counter()
            self.obs, *_ = self.env.step(a)
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
        return wall, cpu, self.per_block * self.env.num_envs


def _quartiles(x: list[float]) -> list[float]:
    q = statistics.quantiles(x, n=4)
    return [q[0], q[2]]


def compare(unit: dict[str, Any], blocks: int, actions: Any) -> dict[str, Any]:
    """Time one unit: ``blocks`` pairs of blocks, this checkout (B) and the revision (A) in turn."""
    from ehagym.physics import jit

    sides = {"A": _Side(unit, "ehagym_rev", actions), "B": _Side(unit, "ehagym", actions)}
    rate: dict[str, list[float]] = {"A": [], "B": []}
    cpu_rate: dict[str, list[float]] = {"A": [], "B": []}
    for i in range(blocks):
        for name in ("A", "B") if i % 2 == 0 else ("B", "A"):
            wall, cpu, steps = sides[name].block()
            rate[name].append(steps / wall)
            cpu_rate[name].append(steps / cpu if cpu > 0 else float("nan"))
    for s in sides.values():
        if s.env is not None:
            s.env.close()
    jit.set_threads(None)
    paired = [b / a for a, b in zip(rate["A"], rate["B"], strict=True)]
    cpu_paired = [b / a for a, b in zip(cpu_rate["A"], cpu_rate["B"], strict=True) if a == a and b == b]
    return {"median_steps_per_s": {k: statistics.median(v) for k, v in rate.items()},
            "ratio_of_medians": statistics.median(rate["B"]) / statistics.median(rate["A"]),
            "paired_median": statistics.median(paired), "paired_quartiles": _quartiles(paired),
            "b_slower_in": f"{sum(r < 1.0 for r in paired)} of {len(paired)} pairs",
            "cpu_paired_median": statistics.median(cpu_paired) if cpu_paired else None,
            "pairs": blocks, "env_steps_per_block": sides["A"].per_block * (
                1 if unit["kind"] == "single" else unit["n"])}


def main() -> None:
    """Export the revision, time every unit, print (and write) the JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rev", help="the earlier revision (a git revision of this repository)")
    p.add_argument("--blocks", type=int, default=40, help="pairs of blocks per row")
    p.add_argument("--units", type=lambda t: [x.strip() for x in t.split(";") if x.strip()], default=None,
                   help="';'-separated row names to time (default: every row)")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON to this file")
    args = p.parse_args()
    if args.blocks < 2:
        raise SystemExit(f"--blocks must be >= 2 (got {args.blocks})")
    units = _units(args.units)
    with tempfile.TemporaryDirectory(prefix="ehagym-rev-") as tmp:
        commit = export(args.rev, Path(tmp))
        sys.path.insert(0, tmp)
        import ehagym_rev

        import ehagym
        from ehagym.bench import _actions

        here = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, check=True, capture_output=True,
                              text=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "ehagym"], cwd=REPO, check=True,
                                    capture_output=True, text=True).stdout.strip())
        rows = {}
        load0 = [round(x, 2) for x in os.getloadavg()]
        for u in units:
            rows[u["name"]] = compare(u, args.blocks, _actions)
            print(f"{u['name']}: paired {rows[u['name']]['paired_median']:.3f}", file=sys.stderr)
        within = [k for k, r in rows.items() if abs(r["paired_median"] - 1.0) <= 0.05]
        worst = max(rows, key=lambda k: abs(rows[k]["paired_median"] - 1.0))
        result = {
            "meta": {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                     "python": platform.python_version(), "cpus": os.cpu_count(),
                     "A": {"rev": args.rev, "commit": commit},
                     "B": {"commit": here, "uncommitted_changes": dirty, "ehagym": ehagym.__file__},
                     "A_imported_from": ehagym_rev.__file__.replace(tmp, "<export>"),
                     "loadavg_start": load0,
                     "loadavg_end": [round(x, 2) for x in os.getloadavg()],
                     "ratio": "B / A (rates)", "clock": "wall (time.perf_counter) and process CPU time"},
            "rows": rows,
            "rows_within_5_percent": f"{len(within)} of {len(rows)}",
            "worst": {"row": worst, "paired_median": rows[worst]["paired_median"]},
        }
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
