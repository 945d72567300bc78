"""Run every benchmark with one command; write ``benchmarks/results.json`` and the README table.

``python benchmarks/run_all.py [--quick] [--skip-ray] [--skip-accuracy]`` runs, in order,
``accuracy.py`` (Radau errors of the steppers: the validated settings the other numbers use),
``kernels.py`` (raw compiled kernels, cold-compile time), ``envs.py`` (through ``gym.make`` /
``gym.make_vec``: single, vector N = 1..1024, BLF-DSC in the loop, reset, memory, profile, numba
against numpy) and ``ray_overhead.py``; each result goes under its name in ``results.json``, and
the summary table between the markers of ``benchmarks/README.md`` is regenerated from it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

# numba's OpenMP workers wait passively in this benchmark process: on a loaded machine spinning
# workers cost a scheduler time slice per parallel batch call (a user's setting wins).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"


def _f(x: float | None, nd: int = 0) -> str:
    if x is None:
        return "-"
    return f"{x:,.{nd}f}"


def table(res: dict) -> str:
    lines = []
    meta = res.get("meta", {})
    lines.append(f"Run: {meta.get('date', '?')}, {meta.get('cpu', '?')}, {meta.get('cpus', '?')} cores, "
                 f"load average {meta.get('loadavg_start', '?')} at start (the box is shared). Rates are "
                 "per CPU second of this process (what a quiet core gives); vector rates are per core.")
    if "envs_rerun" in meta:
        e = meta["envs_rerun"]
        lines[-1] += (f" The environment rows were re-run on {e['date']} (load average "
                      f"{e['loadavg_start']} at start), with the lean single-env step; the other blocks are "
                      "from the run above.")
    acc = res.get("accuracy", {})
    if "cases" in acc:
        lines += ["", "**Accuracy against Radau (rtol 1e-10), largest error over the run**", "",
                  "| case | closest to p_s / p_r [bar] | RODAS4 tol 0.1: y [um] / p [bar] |"
                  " RK4 2e-5 s: y [um] / p [bar] | largest passing RK4 sub-step |",
                  "|---|---|---|---|---|"]
        for name, c in acc["cases"].items():
            ro = next(r for r in c["rodas4"] if r["tol"] == acc.get("rodas4_default_tol", 0.1))
            rk = next((r for r in c["rk4"] if abs(r["substep_s"] - 2e-5) < 1e-12), None)
            ok = [r["substep_s"] for r in c["rk4"] if r["ok"]]
            rk_s = f"{rk['err_um']:.3g} / {rk['err_bar']:.3g}" if rk else "-"
            ok_s = f"{max(ok):.3g} s" if ok else "none in the list"
            lines.append(f"| {name} | {c['closest_to_p_s_bar']:.3f} / {c['closest_to_p_r_bar']:.3f} | "
                         f"{ro['err_um']:.3f} / {ro['err_bar']:.4f} | {rk_s} | {ok_s} |")
    env = res.get("envs", {}).get("envs", {})
    if env:
        lines += ["", "**Environments (gym.make with default wrappers, uniform random actions, 1 kHz)**", "",
                  "| env | backend | single steps/s | with BLF-DSC steps/s (controller us/step) |"
                  " vector N=1 / 16 / 256 / 1024 env steps/s per core | reset us | memory / env |",
                  "|---|---|---|---|---|---|---|"]
        for env_id, byb in env.items():
            for b, r in byb.items():
                blf = r.get("blf_dsc", {})
                blf_s = (f"{_f(blf['steps_per_s'])} ({blf['us_per_step_controller']:.0f})"
                         if "steps_per_s" in blf else blf.get("skipped", "-"))
                vec = " / ".join(_f(v["env_steps_per_s"]) for v in r["vector"])
                mem = r["memory"]["vector_bytes_per_env"] / 1024
                lines.append(f"| {env_id} | {b} | {_f(r['single']['steps_per_s'])} | {blf_s} | {vec} | "
                             f"{r['reset']['single_reset_us']:.0f} | {mem:.1f} KiB |")
    ker = res.get("kernels", {})
    if "eha" in ker:
        lines += ["", "**Compiled kernels alone (one env per call; us of CPU per 1 ms control period)**", "",
                  "| plant | regime | RODAS4 tol 0.1 | its steps / period |"
                  " RK4 2e-5 s (fails the stress case) | RK4 2.5e-6 s | batch N=1024 serial env steps/s |",
                  "|---|---|---|---|---|---|---|"]
        for pl in ("eha", "arm"):
            for reg, r in ker[pl].items():
                b = r["batch"][-1]
                lines.append(f"| {pl} | {reg} | {r['rodas4_us']:.1f} | {r['rodas4_steps_per_period']:.2f} | "
                             f"{r['rk4_2e-5_us']:.1f} | {r['rk4_2.5e-6_us']:.0f} | "
                             f"{_f(b.get('serial_per_cpu_s'))} |")
        comp = ker.get("compile", {}).get("cold", {})
        if "cpu_s" in comp:
            lines.append("")
            warm = ker["compile"]["warm_from_cache"].get("cpu_s", float("nan"))
            lines.append(f"Cold numba compile of every kernel: {comp['cpu_s']:.1f} s CPU "
                         f"({comp['wall_s']:.1f} s wall); from the cache: {warm:.1f} s CPU.")
    ray = res.get("ray", {})
    if ray:
        lines.append("")
        if "skipped" in ray:
            lines.append(f"Ray: skipped ({ray['skipped']}).")
        else:
            lines.append(f"Ray backend: {ray['ray_s_per_episode'] * 1e3:.0f} ms wall per 50-step episode vs "
                         f"{ray['in_process_s_per_episode'] * 1e3:.0f} ms in process; overhead about "
                         f"{ray['ray_overhead_s_per_episode'] * 1e3:.0f} ms per episode "
                         f"(local processes: {ray['local_processes_overhead_s_per_episode'] * 1e3:.0f} ms); "
                         f"ray.init {ray['ray_init_s']:.1f} s.")
    vr = res.get("vector_ratio")
    if vr:
        lines += ["", "**Vector env per-env cost, N = 256 against N = 1** (`vector_ratio.py`; tracking = a "
                  "vectorized P law on the measured errors, random = uniform actions)", "",
                  "| env:regime | us per env step, N = 1 | N = 256 | ratio |", "|---|---|---|---|"]
        for k, v in vr.items():
            lines.append(f"| {k} | {v['us_per_env_step_n1']:.1f} | {v['us_per_env_step_n256']:.1f} | "
                         f"{v['ratio_n256_over_n1']:.3f} |")
    return "\n".join(lines)


def write_readme(res: dict) -> None:
    path = HERE / "README.md"
    text = path.read_text() if path.exists() else f"# Benchmarks\n\n{BEGIN}\n{END}\n"
    if BEGIN not in text:
        text += f"\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1] if END in rest else ""
    path.write_text(f"{head}{BEGIN}\n{table(res)}\n{END}{tail}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (1.5 s sines, fewer steps)")
    ap.add_argument("--skip-ray", action="store_true")
    ap.add_argument("--skip-accuracy", action="store_true", help="reuse the accuracy block of results.json")
    ap.add_argument("--skip-kernels", action="store_true", help="reuse the kernels block of results.json")
    ap.add_argument("--out", type=Path, default=HERE / "results.json")
    args = ap.parse_args()
    import accuracy
    import envs
    import kernels
    import ray_overhead
    import vector_ratio

    old = json.loads(args.out.read_text()) if args.out.exists() else {}
    meta = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "python": sys.version.split()[0],
            "cpu": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "loadavg_start": [round(v, 1) for v in os.getloadavg()], "quick": args.quick}
    res: dict = {"meta": meta}
    t0 = time.perf_counter()
    if args.skip_accuracy and "accuracy" in old:
        res["accuracy"] = old["accuracy"]
    else:
        res["accuracy"] = accuracy.study(args.quick)
    print(f"accuracy done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    args.out.write_text(json.dumps(res, indent=1))
    if args.skip_kernels and "kernels" in old:
        res["kernels"] = old["kernels"]
    else:
        res["kernels"] = kernels.main(args.quick)
    args.out.write_text(json.dumps(res, indent=1))
    print(f"kernels done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    res["envs"] = envs.main(args.quick)
    args.out.write_text(json.dumps(res, indent=1))
    print(f"envs done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    res["vector_ratio"] = vector_ratio.main(args.quick)
    args.out.write_text(json.dumps(res, indent=1))
    res["ray"] = {"skipped": "--skip-ray"} if args.skip_ray else ray_overhead.main()
    res["meta"]["loadavg_end"] = [round(v, 1) for v in os.getloadavg()]
    res["meta"]["total_s"] = time.perf_counter() - t0
    args.out.write_text(json.dumps(res, indent=1))
    write_readme(res)
    print(table(res))


if __name__ == "__main__":
    main()
