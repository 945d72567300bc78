"""Speed of two checkouts of ehagym on the same machine, their runs interleaved row by row.

``python benchmarks/compare_checkouts.py A B [--repeats 5] [--budget N] [--units U1;U2]
[--out FILE]``: ``A`` and ``B`` are git revisions of this repository (exported with ``git archive`` into a
temporary folder) or folders holding a checkout. Each checkout runs in a worker of its own, a fresh
interpreter with ``PYTHONPATH`` set to its checkout, so that it imports that checkout's ``ehagym``
(the worker checks it), and its own numba cache folder; the workers time, on request, one unit of
the speed rows of ``ehagym bench`` through their checkout's own ``ehagym.bench``:

* ``single``: one pass of ``bench.single_rows`` (the peer, the arm and the single EHA under random
  actions, :data:`SINGLE_STEPS` steps each);
* ``vector``: one ``bench._vector_run`` of either env at N = 1, 16, 256 (:data:`NS`), tracking and
  random actions, 1 and 2 threads, ``--budget`` env steps (at least 10 vector steps); the N = 256,
  2-thread runs also time the plant kernel alone on the inputs they recorded (``kernel`` rows).

``--units`` keeps the units named (``;``-separated, as the rows are named), to time the rows in
question with more repeats. Each worker first runs every unit once untimed (it fills its numba cache
and warms its caches). Then, ``--repeats`` times, every unit runs in both workers back to back, the
one going first alternating from unit to unit and from repeat to repeat, so that the two
measurements of a pair are seconds apart and a slow spell of the shared machine falls on both or on
one pair only. The JSON (printed, and written to ``--out``) has per row the median rate of A and of
B and their runs, the ratio of the medians B / A and the median of the paired ratios, and each
side's spread between repeats ((max - min) / median), per wall second and (``cpu_*``; single and
vector rows) per CPU second of the worker's process; the largest ``|ratio - 1|`` over the rows of
each; and in ``meta`` the revisions and the load average at start and end. The peer's row
(gym-electric-motor, the same code in both) shows the drift that remains. The temporary folders are
removed at exit, and no worker outlives the command (each runs in its own process group, killed on
the way out).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, Any

REPO = Path(__file__).resolve().parents[1]
#: Env steps per single-env run (``bench.single_rows``; as ``ehagym bench``).
SINGLE_STEPS = 4000
#: Vector env sizes timed.
NS = (1, 16, 256)
#: Env steps per vector run (as ``ehagym bench``).
BUDGET = 40000
#: Wall-clock limit of one unit in a worker [s].
UNIT_TIMEOUT = 600

_WORKER = r"""
import json, os, sys
root = sys.argv[1]
reply = os.fdopen(os.dup(1), "w")
sys.stdout = sys.stderr  # the replies alone on the pipe
import ehagym
from ehagym import bench
from ehagym.physics import jit
here = os.path.realpath(ehagym.__file__)
if not here.startswith(os.path.realpath(root) + os.sep):
    raise SystemExit(f"imported ehagym from {here}, not from {root}")
reply.write(json.dumps({"ehagym": here}) + "\n")
reply.flush()
for line in sys.stdin:
    unit = json.loads(line)
    rows = {}
    if unit["kind"] == "single":
        for r in bench.single_rows(unit["steps"], 1):
            name = f"single {r['name'] if r['env'] == r['name'] or r.get('effects') else r['env']}"
            rows[name] = {"steps_per_s": r["steps_per_s"], "steps_per_cpu_s": r["steps_per_cpu_s"]}
    else:
        env_id, n, mode, threads, steps = unit["env"], unit["n"], unit["mode"], unit["threads"], unit["steps"]
        record = n == 256 and threads == 2
        wall, k_wall, sim, cpu = bench._vector_run(env_id, n, mode, threads, steps, record)
        rows[f"vector {env_id} N={n} {mode} {threads} thread(s)"] = {
            "steps_per_s": n * steps / wall, "steps_per_cpu_s": n * steps / cpu}
        if record:
            rows[f"kernel {env_id} N={n} {mode} 2 threads"] = {"steps_per_s": n * steps / k_wall}
    jit.set_threads(None)
    reply.write(json.dumps(rows) + "\n")
    reply.flush()
"""


class _Worker:
    """One checkout's worker process (its own process group); :meth:`run` times one unit."""

    def __init__(self, checkout: Path, cache: Path, log: IO[str]) -> None:
        env = dict(os.environ, PYTHONPATH=str(checkout), NUMBA_CACHE_DIR=str(cache))
        self.proc = subprocess.Popen([sys.executable, "-c", _WORKER, str(checkout)], cwd=checkout, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True,
                                     start_new_session=True)
        self.checkout = checkout
        self.imported = self._reply()["ehagym"]

    def _reply(self) -> dict[str, Any]:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the worker of {self.checkout} ended ({self.proc.wait()}); see its log")
        return json.loads(line)

    def run(self, unit: dict[str, Any]) -> dict[str, dict[str, float]]:
        self.proc.stdin.write(json.dumps(unit) + "\n")
        self.proc.stdin.flush()
        return self._reply()

    def kill(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.proc.wait()


def _unit_name(unit: dict[str, Any]) -> str:
    """A unit's name: ``single``, or its vector row's (``vector ENV N=n MODE T thread(s)``)."""
    if unit["kind"] == "single":
        return "single"
    return f"vector {unit['env']} N={unit['n']} {unit['mode']} {unit['threads']} thread(s)"


def _units(budget: int, only: list[str] | None = None) -> list[dict[str, Any]]:
    """The units every repeat times: the single envs, then each vector case (``only``: those named)."""
    units: list[dict[str, Any]] = [{"kind": "single", "steps": SINGLE_STEPS}]
    for env_id in ("ehagym/HydraulicArm-v0", "ehagym/EHA-v0"):
        for mode in ("tracking", "random"):
            for n in NS:
                for threads in (1, 2):
                    units.append({"kind": "vector", "env": env_id, "n": n, "mode": mode, "threads": threads,
                                  "steps": max(10, budget // n)})
    if only is None:
        return units
    names = {_unit_name(u): u for u in units}
    unknown = [o for o in only if o not in names]
    if unknown:
        raise ValueError(f"--units: unknown {unknown}; the units are {sorted(names)}")
    return [names[o] for o in only]


def _checkout(spec: str, tmp: Path, label: str) -> tuple[Path, dict[str, str]]:
    """A folder holding the checkout ``spec`` (a folder as is, or a revision exported into ``tmp``)."""
    folder = Path(spec)
    if folder.is_dir():
        return folder.resolve(), {"spec": spec, "folder": str(folder.resolve())}
    commit = subprocess.run(["git", "rev-parse", "--verify", f"{spec}^{{commit}}"], cwd=REPO, check=True,
                            capture_output=True, text=True).stdout.strip()
    dest = tmp / label
    dest.mkdir()
    archive = subprocess.Popen(["git", "archive", "--format=tar", commit], cwd=REPO, stdout=subprocess.PIPE)
    subprocess.run(["tar", "-x", "-C", str(dest)], stdin=archive.stdout, check=True)
    archive.stdout.close()
    if archive.wait() != 0:
        raise RuntimeError(f"git archive {commit} failed")
    subject = subprocess.run(["git", "log", "-1", "--format=%s", commit], cwd=REPO, check=True,
                             capture_output=True, text=True).stdout.strip()
    return dest, {"spec": spec, "commit": commit, "subject": subject[:200]}


def _summary(a_runs: list[dict[str, dict[str, float]]],
             b_runs: list[dict[str, dict[str, float]]]) -> list[dict[str, Any]]:
    """Per row present in both: medians, ratios B / A (of the medians, and the median paired one)
    and spreads, per wall and per CPU second (run ``i`` of A and of B are a pair)."""
    rows = []
    for name in a_runs[0]:
        if name not in b_runs[0]:
            continue
        row: dict[str, Any] = {"name": name}
        for key, tag in (("steps_per_s", ""), ("steps_per_cpu_s", "cpu_")):
            if key not in a_runs[0][name] or key not in b_runs[0][name]:
                continue
            a = [r[name][key] for r in a_runs]
            b = [r[name][key] for r in b_runs]
            ma, mb = statistics.median(a), statistics.median(b)
            paired = statistics.median(y / x for x, y in zip(a, b, strict=True))
            row.update({f"a_{key}": ma, f"b_{key}": mb, f"{tag}ratio_b_over_a": mb / ma,
                        f"{tag}paired_ratio_b_over_a": paired,
                        f"a_{tag}spread": (max(a) - min(a)) / ma, f"b_{tag}spread": (max(b) - min(b)) / mb,
                        f"a_runs_{key}": a, f"b_runs_{key}": b})
        rows.append(row)
    return rows


def _worst(rows: list[dict[str, Any]], key: str) -> dict[str, Any]:
    have = [r for r in rows if key in r]
    worst = max(have, key=lambda r: abs(r[key] - 1.0))
    return {"max_abs_minus_1": abs(worst[key] - 1.0), "row": worst["name"],
            "rows_within_5_percent": sum(abs(r[key] - 1.0) <= 0.05 for r in have), "rows": len(have)}


def compare(args: argparse.Namespace, workers: list[_Worker]) -> dict[str, Any]:
    """Export both checkouts, warm their workers, time every unit in both, interleaved; the result."""
    meta: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "python": sys.version.split()[0],
        "machine": platform.machine(), "cpus": os.cpu_count(),
        "loadavg_start": [round(v, 2) for v in os.getloadavg()], "repeats": args.repeats,
        "budget_env_steps_per_vector_run": args.budget, "single_steps": SINGLE_STEPS, "vector_ns": list(NS),
        "clock": "wall (time.perf_counter) and the worker's CPU time (time.process_time)",
        "order": "every unit untimed once in each worker, then per repeat every unit in both workers back "
                 "to back, the first of the pair alternating by unit and by repeat",
    }
    units = _units(args.budget, args.units)
    meta["units"] = [_unit_name(u) for u in units]
    with tempfile.TemporaryDirectory(prefix="ehagym-compare-") as tmp_s:
        tmp = Path(tmp_s)
        pair: dict[str, _Worker] = {}
        for label, spec in (("A", args.a), ("B", args.b)):
            folder, meta[label] = _checkout(spec, tmp, label)
            (tmp / f"cache_{label}").mkdir()
            log = open(tmp / f"log_{label}.txt", "w")  # noqa: SIM115 - open while the worker runs
            pair[label] = _Worker(folder, tmp / f"cache_{label}", log)
            workers.append(pair[label])
            meta[label]["ehagym_imported_from"] = pair[label].imported.replace(str(tmp), "<tmp>")
        for label in ("A", "B"):
            t0 = time.perf_counter()
            for unit in units:
                pair[label].run(unit)
            print(f"warm-up {label}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
        got: dict[str, list[dict[str, dict[str, float]]]] = {"A": [], "B": []}
        for i in range(args.repeats):
            t0 = time.perf_counter()
            rows: dict[str, dict[str, dict[str, float]]] = {"A": {}, "B": {}}
            for k, unit in enumerate(units):
                for label in (("A", "B") if (i + k) % 2 == 0 else ("B", "A")):
                    rows[label].update(pair[label].run(unit))
            for label in ("A", "B"):
                got[label].append(rows[label])
            print(f"repeat {i + 1}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    meta["loadavg_end"] = [round(v, 2) for v in os.getloadavg()]
    rows_out = _summary(got["A"], got["B"])
    keys = ("ratio_b_over_a", "paired_ratio_b_over_a", "cpu_ratio_b_over_a", "cpu_paired_ratio_b_over_a")
    return {"meta": meta, "rows": rows_out, "worst": {key: _worst(rows_out, key) for key in keys}}


def main(argv: list[str] | None = None) -> int:
    """Command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", help="baseline: a git revision or a checkout folder")
    p.add_argument("b", help="compared: a git revision or a checkout folder")
    p.add_argument("--repeats", type=int, default=5, help="timed runs of each unit in each checkout")
    p.add_argument("--budget", type=int, default=BUDGET, help="env steps per vector run")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON to this file")
    p.add_argument("--units", type=lambda t: [x.strip() for x in t.split(";") if x.strip()], default=None,
                   help="only these units, ';'-separated ('single', 'vector ehagym/EHA-v0 N=1 random 1 "
                        "thread(s)', ...); default: all")
    args = p.parse_args(argv)
    if args.repeats < 1 or args.budget < 1:
        p.error("--repeats and --budget must be >= 1")
    try:
        _units(args.budget, args.units)
    except ValueError as err:
        p.error(str(err))
    workers: list[_Worker] = []
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the clean-up on a kill too
    try:
        result = compare(args, workers)
    finally:
        for w in workers:
            w.kill()
    text = json.dumps(result, indent=1)
    if args.out is not None:
        args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
