"""Speed of two checkouts of ehagym on the same machine, their runs interleaved.

``python benchmarks/compare_checkouts.py A B [--repeats 5] [--out FILE]``: ``A`` and ``B`` are git
revisions of this repository (exported with ``git archive`` into a temporary folder) or folders
holding a checkout. Each run is a fresh interpreter with ``PYTHONPATH`` set to its checkout, so that
it imports that checkout's ``ehagym`` (the run checks it), and its own numba cache folder; it times
the speed rows of ``ehagym bench`` through that checkout's own ``ehagym.bench``:

* ``single``: ``bench.single_rows`` (the peer, the arm and the single EHA under random actions,
  :data:`SINGLE_STEPS` steps, the median of ``bench.REPEATS`` runs interleaved with each other);
* ``vector``: ``bench._vector_run`` of both envs at N = 1, 16, 256 (:data:`NS`), tracking and
  random actions, 1 and 2 threads, ``--budget`` env steps per run (at least 10 vector steps);
* ``kernel``: the plant kernel alone on the inputs recorded in the N = 256, 2-thread runs.

One untimed run of each checkout first fills its numba cache; then the runs go A, B, A, B, ...
``--repeats`` times each, so that both see the same drift of a shared machine. The JSON (printed,
and written to ``--out``) has per row the median rate of A and of B, their runs, the ratio of the
medians B / A and each side's spread between repeats ((max - min) / median), per wall second and
(``cpu_*``; single and vector rows) per CPU second of the run's process, which a neighbour taking
a core changes less; the largest ``|ratio - 1|`` over the rows of each; and in ``meta`` the
revisions and the load average at start and end. The peer's row (gym-electric-motor, the same
code in both runs) shows the drift that remains.
The temporary folders are removed at exit, and no run outlives the command (each runs in its own
process group, killed on the way out).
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
from typing import Any

REPO = Path(__file__).resolve().parents[1]
#: Env steps per single-env run (``bench.single_rows``; as ``ehagym bench``).
SINGLE_STEPS = 4000
#: Vector env sizes timed.
NS = (1, 16, 256)
#: Env steps per vector run (as ``ehagym bench``).
BUDGET = 40000
#: Wall-clock limit of one run [s].
RUN_TIMEOUT = 1800

_DRIVER = r"""
import json, os, sys
root, out, budget, single_steps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
ns = [int(n) for n in sys.argv[5].split(",")]
import ehagym
from ehagym import bench
from ehagym.physics import jit
here = os.path.realpath(ehagym.__file__)
if not here.startswith(os.path.realpath(root) + os.sep):
    raise SystemExit(f"imported ehagym from {here}, not from {root}")
rows = {}
for r in bench.single_rows(single_steps, bench.REPEATS):
    name = f"single {r['name'] if r['env'] == r['name'] or r.get('effects') else r['env']}"
    rows[name] = {"steps_per_s": r["steps_per_s"], "steps_per_cpu_s": r["steps_per_cpu_s"]}
for env_id in bench.IDS:
    for mode in ("tracking", "random"):
        for n in ns:
            steps = max(10, budget // n)
            for threads in (1, 2):
                record = n == 256 and threads == 2
                wall, k_wall, sim, cpu = bench._vector_run(env_id, n, mode, threads, steps, record)
                rows[f"vector {env_id} N={n} {mode} {threads} thread(s)"] = {
                    "steps_per_s": n * steps / wall, "steps_per_cpu_s": n * steps / cpu}
                if record:
                    rows[f"kernel {env_id} N={n} {mode} 2 threads"] = {"steps_per_s": n * steps / k_wall}
jit.set_threads(None)
with open(out, "w") as f:
    json.dump({"ehagym": here, "rows": rows}, f)
"""


class _Runs:
    """Runs of the driver, each in its own process group; :meth:`kill` ends any still running."""

    def __init__(self) -> None:
        self.live: set[subprocess.Popen] = set()

    def run(self, checkout: Path, cache: Path, args: argparse.Namespace) -> dict[str, Any]:
        with tempfile.NamedTemporaryFile(suffix=".json", dir=cache.parent, delete=False) as f:
            out = Path(f.name)
        env = dict(os.environ, PYTHONPATH=str(checkout), NUMBA_CACHE_DIR=str(cache))
        cmd = [sys.executable, "-c", _DRIVER, str(checkout), str(out), str(args.budget),
               str(SINGLE_STEPS), ",".join(map(str, NS))]
        proc = subprocess.Popen(cmd, cwd=checkout, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.live.add(proc)
        try:
            _, err = proc.communicate(timeout=RUN_TIMEOUT)
        finally:
            self._kill(proc)
        if proc.returncode != 0:
            raise RuntimeError(f"run in {checkout} failed ({proc.returncode}):\n{err[-4000:]}")
        data = json.loads(out.read_text())
        out.unlink()
        return data

    def _kill(self, proc: subprocess.Popen) -> None:
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
        self.live.discard(proc)

    def kill(self) -> None:
        for proc in list(self.live):
            self._kill(proc)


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
    """Per row present in both: medians, ratio B / A and spreads, per wall and per CPU second."""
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
            row.update({f"a_{key}": ma, f"b_{key}": mb, f"{tag}ratio_b_over_a": mb / ma,
                        f"a_{tag}spread": (max(a) - min(a)) / ma, f"b_{tag}spread": (max(b) - min(b)) / mb,
                        f"a_runs_{key}": a, f"b_runs_{key}": b})
        rows.append(row)
    return rows


def compare(args: argparse.Namespace, runs: _Runs) -> dict[str, Any]:
    """Export both checkouts, warm their caches, run them interleaved; the result dict."""
    meta: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "python": sys.version.split()[0],
        "machine": platform.machine(), "cpus": os.cpu_count(),
        "loadavg_start": [round(v, 2) for v in os.getloadavg()], "repeats": args.repeats,
        "budget_env_steps_per_vector_run": args.budget, "single_steps": SINGLE_STEPS, "vector_ns": list(NS),
        "clock": "wall (time.perf_counter)", "order": "one untimed run each, then A, B, A, B, ...",
    }
    with tempfile.TemporaryDirectory(prefix="ehagym-compare-") as tmp_s:
        tmp = Path(tmp_s)
        folders = {}
        for label, spec in (("A", args.a), ("B", args.b)):
            folders[label], meta[label] = _checkout(spec, tmp, label)
            (tmp / f"cache_{label}").mkdir()
        got: dict[str, list[dict[str, float]]] = {"A": [], "B": []}
        for i in range(args.repeats + 1):
            for label in ("A", "B"):
                t0 = time.perf_counter()
                data = runs.run(folders[label], tmp / f"cache_{label}", args)
                meta[label]["ehagym_imported_from"] = data["ehagym"].replace(str(tmp), "<tmp>")
                print(f"{'warm-up' if i == 0 else f'run {i}'} {label}: {time.perf_counter() - t0:.0f} s",
                      file=sys.stderr, flush=True)
                if i > 0:
                    got[label].append(data["rows"])
    meta["loadavg_end"] = [round(v, 2) for v in os.getloadavg()]
    rows = _summary(got["A"], got["B"])
    worst = max(rows, key=lambda r: abs(r["ratio_b_over_a"] - 1.0))
    cpu = [r for r in rows if "cpu_ratio_b_over_a" in r]
    worst_cpu = max(cpu, key=lambda r: abs(r["cpu_ratio_b_over_a"] - 1.0))
    return {"meta": meta, "rows": rows, "max_abs_ratio_minus_1": abs(worst["ratio_b_over_a"] - 1.0),
            "worst_row": worst["name"],
            "max_abs_cpu_ratio_minus_1": abs(worst_cpu["cpu_ratio_b_over_a"] - 1.0),
            "worst_cpu_row": worst_cpu["name"]}


def main(argv: list[str] | None = None) -> int:
    """Command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", help="baseline: a git revision or a checkout folder")
    p.add_argument("b", help="compared: a git revision or a checkout folder")
    p.add_argument("--repeats", type=int, default=5, help="timed runs of each checkout")
    p.add_argument("--budget", type=int, default=BUDGET, help="env steps per vector run")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON to this file")
    args = p.parse_args(argv)
    runs = _Runs()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the clean-up on a kill too
    try:
        result = compare(args, runs)
    finally:
        runs.kill()
    text = json.dumps(result, indent=1)
    if args.out is not None:
        args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
