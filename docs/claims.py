"""Write the results tables and comparative sentences of the README and docs from the committed results.

``python docs/claims.py`` rewrites every block between ``<!-- claims:NAME -->`` and
``<!-- /claims:NAME -->`` in ``README.md`` (:data:`README_BLOCKS`), ``docs/results.md`` (every other
block) and the documents of :data:`DOCS` (``docs/evaluation.md``, ``docs/rl.md``); ``--check``
writes nothing and exits 1 when a document differs from what the data gives
(``tests/test_claims.py`` runs it). A sentence that compares controllers is therefore never typed
by hand: it is computed here, and it changes (or the test fails) when the data does.

Sources (committed):

* ``docs/results/table2.json``: ``ehagym reproduce`` (nominal plant, ideal sensors and 8-bit
  encoder);
* ``docs/results/<benchmark>/summary.json``: ``ehagym evaluate`` runs of the randomized
  benchmarks listed in :data:`RANDOMIZED` (paired per seed);
* ``models/benchmark/paired.json``: the residual-RL benchmark of the earlier models;
* ``models/benchmark/paired_bench.json``, ``grid_pi_bench.json``, ``vecenv_speed_bench.json`` and
  ``models/residual_*_bench/train_info.json``: the residual-RL models of the bench setting;
* ``docs/results/verdicts/<setting>.json``: ``ehagym protocol`` (the verdicts);
* ``benchmarks/results/tuning/**/<controller>.study.json``: single ``ehagym tune`` studies kept as
  data.

Rules of the wording: a difference is called *lower* / *higher* with its relative size; on
paired episodes it is called significant only when the 95 % bootstrap CI of the mean paired
difference excludes zero, else "no significant difference".
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: other documents with generated blocks: path -> the blocks they hold
#: the README's blocks (the front door); every other block of :func:`blocks` lives in docs/results.md
README_BLOCKS = ("headline", "bench_real")
RESULTS_DOC = ROOT / "docs" / "results.md"
DOCS: dict[Path, tuple[str, ...]] = {ROOT / "docs" / "evaluation.md": ("tuning", "protocol"),
                                     ROOT / "docs" / "rl.md": ("rl_bench", "rl_grid", "rl_train"),
                                     ROOT / "docs" / "controllers.md": ("effects",)}
TABLE2 = ROOT / "docs" / "results" / "table2.json"
RL_PAIRED = tuple(ROOT / "models" / "benchmark" / f for f in ("paired.json", "paired_pi_120k.json"))
#: the residual-RL benchmark of the bench setting, its PI trade-off grid, the VecEnv speed, the models
RL_BENCH = ROOT / "models" / "benchmark" / "paired_bench.json"
RL_GRID = ROOT / "models" / "benchmark" / "grid_pi_bench.json"
BENCH = ROOT / "benchmarks" / "results" / "bench.json"
BENCH_RUNS = ROOT / "benchmarks" / "results" / "bench_runs"
RL_SPEEDS = tuple(ROOT / "models" / "benchmark" / f for f in ("vecenv_speed_bench.json",
                                                                "vecenv_speed_bench_ppo.json"))
RL_VALIDATION = ROOT / "models" / "benchmark" / "validation_bench.json"
#: blocks that only the documents of :data:`DOCS` hold (not the README)
DOC_ONLY = ("rl_grid", "tuning", "effects")
RL_BENCH_MODELS = ("residual_pi_sac_bench", "residual_blf_dsc_sac_bench", "residual_blf_dsc_td3_bench",
                   "residual_blf_dsc_ppo_bench")
#: randomized benchmarks of the README: block name -> summary.json folder
RANDOMIZED: dict[str, Path] = {
    "randomized_true": ROOT / "docs" / "results" / "randomized_arm_100",
    "randomized_paper_bounds": ROOT / "docs" / "results" / "randomized_arm_100_paper_bounds",
    "fresh_true": ROOT / "docs" / "results" / "fresh_200_true",
    "fresh_paper_bounds": ROOT / "docs" / "results" / "fresh_200_paper_bounds",
    "fresh_tuned_true": ROOT / "docs" / "results" / "fresh_tuned_6000_true",
    "fresh_tuned_paper_bounds": ROOT / "docs" / "results" / "fresh_tuned_6000_paper_bounds",
    "fresh7000_true": ROOT / "docs" / "results" / "fresh_7000_true",
    "fresh7000_paper_bounds": ROOT / "docs" / "results" / "fresh_7000_paper_bounds",
}
#: the ideal-setting tuning results as ``ehagym evaluate`` labels them (``config:FILE``)
TUNED_BLF = "config:controllers/tuned/ideal/blf_dsc.yaml"
TUNED_QLF = "config:controllers/tuned/ideal/qlf_dob.yaml"
#: per block: the controller judged (paired against the others) and its references, in order
#: (default: ``blf_dsc`` against ``blf_dsc_plain``, ``qlf_dob``, ``pi`` where present)
JUDGED: dict[str, tuple[str, tuple[str, ...]]] = {
    "fresh_tuned_true": (TUNED_BLF, (TUNED_QLF, "pi", "blf_dsc")),
    "fresh_tuned_paper_bounds": (TUNED_BLF, (TUNED_QLF, "pi", "blf_dsc")),
    "fresh7000_true": (TUNED_BLF, (TUNED_QLF, "pi", "blf_dsc")),
    "fresh7000_paper_bounds": (TUNED_BLF, (TUNED_QLF, "pi", "blf_dsc")),
}
#: the robustness bounds the judged controller is held to (shares of feasible / finished episodes)
FAIL_BOUND = 0.01
Z1_BOUND = 0.01

ARMS = ("upper", "fore")
ARM_NAME = {"upper": "upper arm", "fore": "forearm"}
#: the cell separator of "upper arm | forearm" pairs inside a Markdown table
SEP = " \\| "
NAMES = {
    "pi": "PI",
    "pi_tuned": "PI (tuned)",
    "qlf_dob": "QLF-DOB",
    "qlf_dob_matched": "QLF-DOB (matched)",
    "blf_dsc": "BLF-DSC",
    "blf_dsc_paper": "BLF-DSC (printed gains)",
    "blf_dsc_bench": "BLF-DSC (bench)",
}
DESCR = {
    "pi": "(k_p = 100, k_i = 15)",
    "pi_tuned": "(faster PI gains)",
    "qlf_dob": "(eq. (23), default gains)",
    "qlf_dob_matched": "(BLF-DSC's poles)",
    "blf_dsc": "(proposed, default gains)",
    "blf_dsc_paper": "(printed gains)",
}
#: description of a row whose config is an `ehagym tune` study's winner
DESCR_TUNED = {"pi_tuned": "(PI, `ehagym tune`)", "qlf_dob": "(eq. (23), `ehagym tune`)",
               "blf_dsc": "(proposed, `ehagym tune`)"}


def _descr(t2: dict[str, Any], setting: str, name: str) -> str:
    """Row description: from the config source in ``table2.json["configs"]``."""
    src = (t2.get("configs") or {}).get(setting, {}).get(name, "")
    if src.startswith("controllers/tuned/") and name in DESCR_TUNED:
        return DESCR_TUNED[name]
    return DESCR.get(name, "")
PAPER_COL = {"pi": "PI", "qlf_dob": "QLFDOB", "blf_dsc": "Proposed"}


def _f(x: float | None, nd: int = 3) -> str:
    """A number with ``nd`` significant digits (at least 2 decimals below 10), or '-'."""
    if x is None or not math.isfinite(x):
        return "-"
    if abs(x) >= 10:
        return f"{x:.1f}"
    return f"{x:.{nd}g}" if abs(x) < 0.1 else f"{x:.2f}"


def _rel(a: float, b: float) -> str:
    """``a`` relative to ``b`` as '+12 %' / '-40 %' / '3.1x'."""
    if b == 0 or not (math.isfinite(a) and math.isfinite(b)):
        return "-"
    r = a / b
    if r >= 2.0:
        return f"{r:.1f}x"
    if r <= 0.5:
        return f"1/{1 / r:.1f}"
    return f"{100 * (r - 1):+.0f} %"


def _cmp(a: float, b: float, tol: float = 0.05) -> str:
    """'lower' / 'higher' / 'about the same' (within ``tol`` relative)."""
    if abs(a - b) <= tol * abs(b):
        return "about the same as"
    return "lower than" if a < b else "higher than"


# ---- the reproduction (table2.json) ---------------------------------------------------------------


def _cell(row: dict[str, Any], key: str) -> str:
    return " \\| ".join(_f(row[a].get(key)) for a in ARMS)


def reproduction(t2: dict[str, Any]) -> str:
    """Table II excerpt, ideal sensors, beside the paper's bench numbers."""
    ideal = t2["setting"]["ideal"]
    paper = t2["meta"]["paper_table2"]
    lines = [
        "| controller | e_max | sigma_e | x3bar_max | paper (bench): e_max, sigma_e, x3bar_max |",
        "|---|---|---|---|---|",
    ]
    for name, row in ideal.items():
        label = f"`{name}` {_descr(t2, 'ideal', name)}".rstrip()
        fail = row[ARMS[0]].get("failed")
        pcol = PAPER_COL.get(name)
        ptxt = ""
        if pcol:
            p = paper[pcol]
            ptxt = f"{pcol}: " + ", ".join(
                " \\| ".join(_f(p[a][k]) for a in ARMS) for k in ("e_max_mm", "sigma_e_mm", "x3bar_max_bar")
            )
        if fail:
            m = re.search(r"\((\w+)\) at t = ([0-9.]+) s", fail)
            fail = f"{m.group(1).replace('_', ' ')} at {m.group(2)} s" if m else fail
            lines.append(f"| {label} | fails: {fail} | | | {ptxt} |")
        else:
            lines.append(
                f"| {label} | {_cell(row, 'e_max_mm')} | {_cell(row, 'sigma_e_mm')} | "
                f"{_cell(row, 'x3bar_max_bar')} | {ptxt} |"
            )
    enc = t2["setting"].get("encoder8bit", {})
    parts = []
    for n, r in enc.items():
        fail = r[ARMS[0]].get("failed")
        m = re.search(r"\((\w+)\) at t = ([0-9.]+) s", fail or "")
        if not fail:
            parts.append(f"`{n}` {_cell(r, 'e_max_mm')} mm")
        else:
            why = f" ({m.group(1).replace('_', ' ')} at {m.group(2)} s)" if m else ""
            parts.append(f"`{n}` fails{why}")
    if parts:
        lines += ["", "With the 8-bit encoder (e_max, upper arm \\| forearm): " + ", ".join(parts) + "."]
    return "\n".join(lines)


def _ok(row: dict[str, Any]) -> bool:
    return not row[ARMS[0]].get("failed")


def verdicts(t2: dict[str, Any]) -> str:
    """The nominal-plant findings, computed from table2.json."""
    ideal = t2["setting"]["ideal"]
    out = []
    model_based = [n for n in ("qlf_dob", "blf_dsc") if n in ideal and _ok(ideal[n])]
    if "pi" in ideal and _ok(ideal["pi"]) and model_based:
        ratios = [ideal["pi"][a]["e_max_mm"] / ideal[n][a]["e_max_mm"] for n in model_based for a in ARMS]
        out.append(
            f"* **Against PI** (nominal plant, ideal sensors): {' and '.join(NAMES[n] for n in model_based)} "
            f"reach an e_max {min(ratios):.0f}-{max(ratios):.0f}x lower than PI's on both arms."
        )
    if {"qlf_dob", "blf_dsc"} <= set(model_based):
        b, q = ideal["blf_dsc"], ideal["qlf_dob"]
        arms = []
        for a in ARMS:
            eb, eq = b[a]["e_max_mm"], q[a]["e_max_mm"]
            arms.append(f"{ARM_NAME[a]}: {_f(eb)} vs {_f(eq)} mm ({_rel(eb, eq)}, {_cmp(eb, eq)} QLF-DOB)")
        viol = [b[a].get("z1_violation_fraction") for a in ARMS]
        barrier = (
            "|z1| stays below the barrier k_c1 over the whole metric window (t >= 0.5 s)"
            if all(v == 0 for v in viol)
            else f"|z1| >= k_c1 on {', '.join(_f(100 * v) for v in viol)} % of the samples"
        )
        out.append(
            f"* **BLF-DSC against QLF-DOB** on the nominal plant, e_max: {'; '.join(arms)}; {barrier}."
        )
    working = [n for n, r in ideal.items() if _ok(r)]
    if working:
        paper = t2["meta"]["paper_table2"]
        ours = ", ".join(
            f"`{n}` " + SEP.join(_f(ideal[n][a]["x3bar_max_bar"]) for a in ARMS) for n in working
        )
        reported = ", ".join(
            f"{col} " + SEP.join(_f(paper[col][a]["x3bar_max_bar"]) for a in ARMS)
            for col in ("Proposed", "QLFDOB", "PI")
        )
        out.append(
            f"* **Load-pressure peaks** (x3bar_max, upper arm \\| forearm): {ours} bar; the paper's bench "
            f"reports {reported} bar."
        )
    return "\n".join(out)


# ---- randomized benchmarks (summary.json, paired) ------------------------------------------------


def _pct(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.2f}"


def randomized(name: str) -> str:
    """Robustness headline and e_max per controller, and paired comparisons of BLF-DSC."""
    from ehagym.evaluation.paired import load_result, paired_table

    folder = RANDOMIZED[name]
    raw = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    rel = folder.relative_to(ROOT).as_posix()
    lines = [
        f"From `{rel}/summary.json` ({len(raw['seeds'])} seeds from {raw['seeds'][0]}):",
        "",
        "| controller | finished feasible / failed / infeasible | failed (share of feasible) | "
        "abs(z1) >= k_c1, 0-0.5 s / t >= 0.5 s (%) | RMS error (mm) | e_max upper arm (mm) | "
        "e_max forearm (mm) | TV(u) upper arm / forearm (V/s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in raw["controllers"]:
        s = raw["summaries"][c]
        h = s["headline"]
        cells = []
        for a in s["feasible"]["actuators"]:
            e = a["e_max"]
            cells.append(
                "-"
                if not e.get("n")
                else f"{_f(e['mean'] * 1e3)} [{_f(e['ci_low'] * 1e3)}, {_f(e['ci_high'] * 1e3)}]"
            )
        cells += ["-"] * (2 - len(cells))
        tv = [a["u_total_variation"] for a in s["feasible"]["actuators"]]
        cells.append(" / ".join("-" if not t.get("n") else _f(t["mean"]) for t in tv) or "-")
        rms = h.get("rmse")
        lines.append(
            f"| `{c}` | {h['n_finished_feasible']} / {s['n_failed']} / {s['n_infeasible']} | "
            f"{h['n_failed_feasible']} of {h['n_feasible']} ({100 * h['failed_feasible_share']:.1f} %) | "
            f"{_pct(h.get('z1_violation_fraction_start'))} / {_pct(h.get('z1_violation_fraction'))} | "
            f"{'-' if rms is None else _f(rms * 1e3)} | {cells[0]} | {cells[1]} | {cells[2]} |"
        )
    res = load_result(folder)
    judged, wanted = JUDGED.get(name, ("blf_dsc", ("blf_dsc_plain", "qlf_dob", "pi")))
    refs = [c for c in wanted if c in res.controllers]
    if judged in res.controllers:
        lines += ["", _bound_line(judged, raw["summaries"][judged]["headline"])]
    if judged in res.controllers and refs:
        rows = paired_table(res, [(judged, r) for r in refs], metrics=("rmse", "e_max"))
        lines.append("")
        for r in refs:
            mine = [x for x in rows if x["reference"] == r]
            parts = []
            for row in mine:
                arm = "upper arm" if row["actuator"] == 0 else "forearm"
                d, lo, hi = (1e3 * row[k] for k in ("diff_mean", "ci_low", "ci_high"))
                verdict = (
                    ("lower" if d < 0 else "higher") if row["significant"] else "no significant difference"
                )
                parts.append(
                    f"{row['metric']} {arm} {d:+.3g} mm [{lo:+.3g}, {hi:+.3g}] "
                    f"({100 * row['rel_change']:+.0f} %, {verdict})"
                )
            lines.append(
                f"* Paired, `{judged}` minus `{r}` on the {mine[0]['n']} seeds both finish: "
                + "; ".join(parts)
                + "."
            )
    return "\n".join(lines)


def _bound_line(name: str, h: dict[str, Any]) -> str:
    """``name`` against the robustness bounds: failures among the feasible, z1 violations when finished."""
    share, z1s, z1w = h["failed_feasible_share"], h.get("z1_violation_fraction_start"), h.get(
        "z1_violation_fraction")

    def held(v: float | None, bound: float) -> str:
        return "-" if v is None else ("within" if v <= bound else "over")

    return (f"Bounds (`{name}`): {h['n_failed_feasible']} of {h['n_feasible']} feasible episodes lost "
            f"({100 * share:.2f} %, {held(share, FAIL_BOUND)} the {100 * FAIL_BOUND:.0f} % bound); "
            f"abs(z1) >= k_c1 in {_pct(z1s)} % of the start and {_pct(z1w)} % of the window of the "
            f"finished ones ({held(max(z1s or 0.0, z1w or 0.0), Z1_BOUND)} the "
            f"{100 * Z1_BOUND:.0f} % bound).")


# ---- residual RL (models/benchmark/paired.json) ------------------------------------------------


def rl(files: list[dict[str, Any]]) -> str:
    """Paired RMS change of each committed residual model against its base (one or more benchmarks)."""
    rows = [r for paired in files for r in paired["randomized"]["paired"]]
    lines = [
        "| model | base | RMS error change (mm), upper arm | forearm | TV(u) base -> model (V/s) |",
        "|---|---|---|---|---|",
    ]
    for cand in dict.fromkeys(r["candidate"] for r in rows):
        mine = [r for r in rows if r["candidate"] == cand]
        ref = mine[0]["reference"]
        cells = []
        for i in (0, 1):
            r = next(x for x in mine if x["actuator"] == i and x["metric"] == "rmse")
            sig = "" if r["significant"] else ", n.s."
            cells.append(
                f"{1e3 * r['diff_mean']:+.2f} [{1e3 * r['ci_low']:+.2f}, {1e3 * r['ci_high']:+.2f}] "
                f"({100 * r['rel_change']:+.0f} %{sig})"
            )
        tv = [
            next(x for x in mine if x["actuator"] == i and x["metric"] == "u_total_variation") for i in (0, 1)
        ]
        tvs = " \\| ".join(f"{_f(t['reference_mean'])} -> {_f(t['candidate_mean'])}" for t in tv)
        lines.append(f"| `{cand.split(':', 1)[-1]}` | `{ref}` | {cells[0]} | {cells[1]} | {tvs} |")
    n = "/".join(sorted({str(p["randomized"]["n_episodes"]) for p in files}))
    lines += [
        "",
        f"Mean paired difference [95 % bootstrap CI] over the {n} held-out randomized episodes "
        "(seeds never trained on) that both finish; n.s.: the CI contains zero.",
    ]
    return "\n".join(lines)


# ---- residual RL in the bench setting (models/benchmark/paired_bench.json) --------------------------


def _ci(r: dict[str, Any], k: float = 1e3, nd: int = 2) -> str:
    """``diff [lo, hi] (rel)`` of a paired row, in display units ``k``."""
    rel = "-" if not math.isfinite(r["rel_change"]) else f"{100 * r['rel_change']:+.0f} %"
    return (f"{k * r['diff_mean']:+.{nd}f} [{k * r['ci_low']:+.{nd}f}, {k * r['ci_high']:+.{nd}f}] ({rel}"
            f"{'' if r['significant'] else ', n.s.'})")


def _row(rows: list[dict[str, Any]], cand: str, metric: str, i: int) -> dict[str, Any]:
    return next(r for r in rows if r["candidate"] == cand and r["metric"] == metric and r["actuator"] == i)


def _verdict(rows: list[dict[str, Any]], cand: str, metric: str) -> str:
    """'lowers ... significantly' / 'raises ...' / 'no significant difference', over both actuators."""
    parts = []
    for i, arm in enumerate(ARMS):
        r = _row(rows, cand, metric, i)
        if not r["significant"]:
            parts.append(f"no significant change on the {ARM_NAME[arm]}")
        else:
            word = "lower" if r["diff_mean"] < 0 else "higher"
            parts.append(f"significantly {word} on the {ARM_NAME[arm]} ({100 * r['rel_change']:+.0f} %)")
    return "; ".join(parts)


def rl_bench(d: dict[str, Any]) -> str:
    """The analytic controllers and the residual models on the bench setting's held-out episodes."""
    rows, fr, summ = d["paired"], d["failure_rates"], d["summary"]
    lines = [
        f"Bench setting: `{d['env_id']}` with `{d['env_kwargs']}`, {d['n_episodes']} held-out episodes "
        f"(seeds {d['seeds'][0]}-{d['seeds'][1]}, never trained, tuned or validated on), metrics for "
        f"t >= {d['transient_s']:g} s; analytic controllers with the bench configs the verdict protocol "
        f"ships (`configs/{d['base_configs']['pi'].rsplit('/', 1)[0]}/`)."
        + "".join(f" `{n}` is not in the tables: no bench config is shipped for it "
                  f"(`{x['verdict']}`: {x['not_promoted']})." for n, x in d.get("left_out", {}).items()),
        "",
        "| controller | feasible episodes | failed (feasible) | RMS error (mm), upper arm \\| forearm "
        "| e_max (mm) | TV(u) (V/s) |",
        "|---|---|---|---|---|---|",
    ]
    for c, s in summ.items():
        f = fr[c]
        cells = [SEP.join(_f(1e3 * s[str(i)][m]["mean"]) if m != "u_total_variation"
                          else _f(s[str(i)][m]["mean"]) for i in (0, 1))
                 for m in ("rmse", "e_max", "u_total_variation")]
        lines.append(f"| `{c.split(':', 1)[-1]}` | {f['n_feasible']} | {f['failed_feasible']} "
                     f"({100 * f['failure_rate_feasible']:.0f} %) | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Means over each controller's finished feasible episodes. Paired against the base, per seed "
        "(mean difference [95 % bootstrap CI] (relative change); n.s.: the CI contains zero):",
        "",
        "| model | base | n | RMS change (mm), upper arm | forearm | e_max change (mm), upper arm | forearm "
        "| TV(u) change (V/s), upper arm | forearm | failure rate (feasible), base -> model, change |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cand, base in d["pairs"]:
        r0 = _row(rows, cand, "rmse", 0)
        cells = [_ci(_row(rows, cand, "rmse", i)) for i in (0, 1)]
        cells += [_ci(_row(rows, cand, "e_max", i)) for i in (0, 1)]
        cells += [_ci(_row(rows, cand, "u_total_variation", i), k=1.0, nd=1) for i in (0, 1)]
        fc = next(x for x in d["failure_change"] if x["candidate"] == cand)
        fail = (f"{100 * fc['reference_rate']:.0f} % -> {100 * fc['candidate_rate']:.0f} %, "
                f"{100 * fc['diff_mean']:+.0f} [{100 * fc['ci_low']:+.0f}, {100 * fc['ci_high']:+.0f}] pts"
                f"{'' if fc['significant'] else ' (n.s.)'}")
        lines.append(f"| `{cand.split(':', 1)[-1]}` | `{base}` | {r0['n']} | " + " | ".join(cells)
                     + f" | {fail} |")
    lines.append("")
    for cand, base in d["pairs"]:
        lines.append(f"- `{cand.split(':', 1)[-1]}` against `{base}`: RMS error: "
                     f"{_verdict(rows, cand, 'rmse')}. TV(u): {_verdict(rows, cand, 'u_total_variation')}.")
    for base in dict.fromkeys(b for _, b in d["pairs"]):
        mine = [c for c, b in d["pairs"] if b == base]
        gain = [c for c in mine if all(_row(rows, c, "rmse", i)["significant"]
                                       and _row(rows, c, "rmse", i)["diff_mean"] < 0 for i in (0, 1))]
        worse = [c for c in mine if any(_row(rows, c, "rmse", i)["significant"]
                                        and _row(rows, c, "rmse", i)["diff_mean"] > 0 for i in (0, 1))]
        names = ", ".join(f"`{c.split(':', 1)[-1]}`" for c in gain) or "none"
        lines.append(f"- On `{base}`, {len(mine)} residual model(s): the RMS error is significantly lower on "
                     f"both actuators for {names}; significantly higher on at least one actuator for "
                     f"{len(worse)} of them.")
    return "\n".join(lines)


def rl_grid(d: dict[str, Any]) -> str:
    """The PI trade-off grid (validation seeds): RMS change against TV(u) change per point."""
    lines = [
        f"Residual SAC on `pi` ({d['points'][0]['decisions']} decisions per point), paired against `pi` on "
        f"the validation seeds {d['seeds'][0]}-{d['seeds'][1]} (`models/benchmark/grid_pi_bench.json`, "
        "`docs/img/rl_grid_pi_bench.png`):",
        "",
        "| scale | tv_weight (1/(V/s)) | n | RMS change (mm), upper arm | forearm "
        "| TV(u) change (V/s), upper arm | forearm |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in d["points"]:
        rows = p["paired"]
        cand = rows[0]["candidate"]
        cells = [_ci(_row(rows, cand, "rmse", i)) for i in (0, 1)]
        cells += [_ci(_row(rows, cand, "u_total_variation", i), k=1.0, nd=1) for i in (0, 1)]
        lines.append(f"| {p['scale']:g} | {p['tv_weight']:g} | {rows[0]['n']} | " + " | ".join(cells) + " |")
    def sig(p: dict[str, Any], sign: float) -> list[bool]:
        r = [_row(p["paired"], p["paired"][0]["candidate"], "rmse", i) for i in (0, 1)]
        return [x["significant"] and sign * x["diff_mean"] > 0 for x in r]

    worse = sum(all(sig(p, 1.0)) for p in d["points"])
    better = sum(any(sig(p, -1.0)) for p in d["points"])
    lines += ["", f"At this budget {worse} of the {len(d['points'])} points have a significantly higher RMS "
                  f"error than `pi` on both actuators, and {better} a significantly lower one on either."]
    val = json.loads(RL_VALIDATION.read_text(encoding="utf-8"))["models"]["residual_pi_sac_bench"]
    cells = [f"`{r['controller'].split(':', 1)[-1]}` ({r['decisions']} decisions) {r['rmse_mm']:.2f} mm"
             for r in val["candidates"] if "decisions" in r and not r["controller"].endswith("/best")]
    base = val["candidates"][-1]
    lines += ["", "The same config at more decisions, on the validation seeds (RMS error, mean over the "
                  "actuators and the seeds all finish; `models/benchmark/validation_bench.json`): "
                  + "; ".join(cells)
              + f"; `{base['controller']}` {base['rmse_mm']:.2f} mm."]
    return "\n".join(lines)


def rl_train() -> str:
    """Training budget and time of each bench model, and the batched VecEnv's speed-up."""
    lines = ["| model | algorithm | decisions | env steps | envs | wall time (s) | decisions/s | committed |",
             "|---|---|---|---|---|---|---|---|"]
    for name in RL_BENCH_MODELS:
        info = json.loads((ROOT / "models" / name / "train_info.json").read_text(encoding="utf-8"))
        lines.append(f"| `models/{name}` | {info['algo'].upper()} | {info['num_timesteps']} "
                     f"| {info['env_steps']} | {info['n_envs']} | {info['wall_time_s']:.0f} "
                     f"| {info['decisions_per_s']:.0f} | {info['committed']} |")
    seeds = json.loads((ROOT / "models" / "residual_blf_dsc_sac_bench" / "seeds.json")
                       .read_text(encoding="utf-8"))
    walls = ", ".join(f"{w:.0f}" for w in seeds["wall_time_s"].values())
    lines += ["", f"The three SAC-on-BLF-DSC training seeds took {walls} s. Wall times are on the shared "
                  "2-core machine, with other engineers' jobs running. Batched VecEnv against "
                  "`train.batched: false`, alternating runs of the same config:", ""]
    for path in RL_SPEEDS:
        if not path.is_file():
            continue
        sp = json.loads(path.read_text(encoding="utf-8"))
        n = sum(r["batched"] for r in sp["runs"])
        lines.append(
            f"- `{sp['config']}` ({sp['n_envs']} envs, {sp['runs'][0]['decisions']} decisions, {n} runs "
            f"each, "
            f"`models/benchmark/{path.name}`): median {sp['median_decisions_per_s']['batched']:.0f} against "
            f"{sp['median_decisions_per_s']['dummy']:.0f} decisions/s, {sp['speedup_wall']:.2f}x wall clock, "
            f"{sp['speedup_cpu']:.2f}x per CPU second.")
    val = json.loads(RL_VALIDATION.read_text(encoding="utf-8"))
    for lab, dg in val.get("diagnostics", {}).items():
        me, base = dg["rows"][0], dg["rows"][-1]
        lines += ["", f"Diagnostic `{lab.split(':', 1)[-1]}` ({dg['note']}): on the validation seeds "
                      f"{val['seeds'][0]}-{val['seeds'][1]} RMS error {me['rmse_mm']:.2f} mm against "
                      f"`{base['controller']}`'s {base['rmse_mm']:.2f} mm, TV(u) {me['tv_V_per_s']:.0f} "
                      f"against {base['tv_V_per_s']:.0f} V/s (`models/benchmark/validation_bench.json`)."]
    return "\n".join(lines)


# ---- tuning studies (ehagym tune, study.json) ------------------------------------------------------

#: settings of the tuning studies, in table order
TUNE_SETTINGS = ("bench", "encoder8bit", "ideal")
TUNE_CONTROLLERS = ("pi", "qlf_dob", "blf_dsc")
#: single studies kept as data (``<folder>/<controller>.study.json``); the protocol's restarts are
#: under ``benchmarks/results/protocol`` and are reported by the verdict files
TUNING_DATA = ROOT / "benchmarks" / "results" / "tuning"


def tuning_studies() -> list[dict[str, Any]]:
    """Every single study kept as data under ``benchmarks/results/tuning``, in table order."""
    out = []
    for f in sorted(TUNING_DATA.glob("**/*.study.json")):
        rec = json.loads(f.read_text(encoding="utf-8"))
        if rec.get("setting") in TUNE_SETTINGS and rec.get("controller") in TUNE_CONTROLLERS:
            rec["_path"] = f.relative_to(ROOT).as_posix()
            out.append(rec)
    key = {(s, c): i for i, (s, c) in enumerate((s, c) for s in TUNE_SETTINGS for c in TUNE_CONTROLLERS)}
    return sorted(out, key=lambda r: (key[r["setting"], r["controller"]], r["_path"]))


def _fails(plants: list[str]) -> str:
    return f", fails {len(plants)}" if plants else ""


def tuning(studies: list[dict[str, Any]]) -> str:
    """Table of the single studies kept as data (winner beside the default config); no ranking."""
    if not studies:
        return "No single tuning study is kept as data."
    lines = [
        "| setting | controller | trials | sampler seed | winner | J_train: winner (default) "
        "| J_rescore: winner (default) | unexplained edge hits | study | wall time |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    n_held = 0
    for r in studies:
        d = r.get("default") or {}
        n_held = len(r.get("heldout_seeds", []))
        win = next(x for x in r["rescore"] if x["slot"] == r["best_slot"])
        edges = ", ".join(f"`{e['param']}` {e['edge']}" for e in r["edge_hits"]) or "none"
        who = "the default config" if r.get("winner_is_default") else f"slot {r['best_slot']}"
        if "m_model" in r["best_params"]:
            who += f", `m_model` {r['best_params']['m_model']}"
        lines.append(
            f"| {r['setting']} | `{r['controller']}` | {r['n_trials']} | {r['seed']} | {who} | "
            f"{_f(r['best_train_value'])} ({_f(d.get('train_value'))}) | "
            f"{_f(r['best_value'])}{_fails(win['failed_plants'])} "
            f"({_f(d.get('rescore_value'))}{_fails(d.get('failed_plants', []))}) | {edges} | "
            f"`{r['_path'].rsplit('/', 1)[0]}/` | {r['wall_time_s'] / 60:.0f} min |"
        )
    lines += ["", f"J: the tuning objective (`docs/evaluation.md`) on the training plants and on the "
              f"{n_held} re-score plants, which both pick the winner and report it, so J_rescore is not a "
              "held-out score; one study per row, limits as penalties. A J above 500 means a failed plant "
              "(at least 1000 each); fails N: N re-score plants failed. No ranking is drawn from these "
              "rows: the verdicts are the protocol's (restarts, a selection set, a final test and the "
              "ranking rule)."]
    return "\n".join(lines)


# ---- speed ----------------------------------------------------------------------------------------
def _bench_row(rows: list[dict[str, Any]], **match: Any) -> dict[str, Any]:
    return next(r for r in rows if all(r.get(k) == v for k, v in match.items()))


def _peer_row(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The single-env row of the speed peer (the one single row that is not an ehagym env)."""
    return next(r for r in rows if r["group"] == "single"
                and r["env"] not in ("ehagym/HydraulicArm-v0", "ehagym/EHA-v0"))


def speed(d: dict[str, Any], runs: list[dict[str, Any]] | None = None) -> str:
    """The speed table of one ``ehagym bench`` run, its targets and its start-up and controller rows.

    ``runs``: every kept run (:func:`bench_runs`), summarized below the table.
    """
    rows = d["rows"]
    arm, eha = "ehagym/HydraulicArm-v0", "ehagym/EHA-v0"
    peer = _peer_row(rows)
    single = _bench_row(rows, group="single", env=arm)
    single_eha = _bench_row(rows, group="single", env=eha)
    p = peer["steps_per_s"]

    def num(x: float) -> str:
        return f"{x:,.0f}"

    out = [f"One run, {d['meta']['date']} (load average {d['meta']['loadavg_start']} at its start):", "",
           "| | steps/s (wall) | x peer |", "|---|---|---|",
           f"| peer, `Cont-CC-PMSM-v0`, random actions | {num(p)} | 1 |",
           f"| `ehagym/HydraulicArm-v0` single env, random actions, `gym.make` "
           f"| {num(single['steps_per_s'])} | {single['steps_per_s'] / p:.2f} |",
           f"| `ehagym/EHA-v0` single env, random actions "
           f"| {num(single_eha['steps_per_s'])} | {single_eha['steps_per_s'] / p:.2f} |"]
    vec = {}
    for mode, label in (("tracking", "tracking"), ("random", "random actions")):
        v = vec[mode] = _bench_row(rows, group="vector", env=arm, n_envs=256, actions=mode, threads=2)
        k = _bench_row(rows, group="kernel", env=arm, actions=mode)
        each = ", ".join(num(x) for x in v.get("runs_steps_per_s", [v["steps_per_s"]]))
        out.append(f"| arm vector env N = 256, {label}, 2 threads (env steps/s; median of {each}) "
                   f"| {num(v['steps_per_s'])} ({v['steps_per_s'] / k['steps_per_s']:.2f} of the kernel "
                   f"alone, {num(k['steps_per_s'])}) | {v['steps_per_s'] / p:.1f} |")
    one = _bench_row(rows, group="vector", env=arm, n_envs=256, actions="tracking", threads=1)
    targets = {"single_arm_over_peer": "single arm env {t:g}x the peer",
               "vector256_tracking_2threads_over_peer": "N = 256 tracking on 2 threads {t:g}x the peer",
               "vector256_random_2threads_over_kernel": "N = 256 random actions {t:.0%} of the kernel's rate",
               "harness_evaluate_over_vector256_tracking":
                   "the evaluate command {t:g} of the N = 256 tracking rate",
               "harness_tune_over_vector256_tracking": "a study's trials {t:g} of the N = 256 tracking rate",
               "single_arm_effects_over_off": "single arm env with every bench effect on {t:.0%} of it off",
               "vector256_effects_over_off": "N = 256 tracking with every bench effect on {t:.0%} of it off"}
    held = [f"{targets[k].format(t=v['target'])}: {v['value']:.3g}, {'held' if v['held'] else 'NOT held'}"
            for k, v in d["done_when"].items()]
    ctrl = [r for r in rows
            if r["group"] == "controllers" and r.get("controller") and not r.get("log_signals")]
    lone = [r["value"] for r in ctrl if r["batch"] == 1]
    batch = [r["value"] for r in ctrl if r["batch"] > 1]
    plant = next(r for r in rows
                 if r["group"] == "controllers" and r.get("controller") is None and r["batch"] == 1)
    cold = _bench_row(rows, group="compile", kind="cold")
    warm = _bench_row(rows, group="compile", kind="warm")
    gain = vec["tracking"]["steps_per_s"] / one["steps_per_s"]
    out += ["", "Targets in this run: " + "; ".join(held) + ". "
            f"The N = 256 tracking row on one thread: {num(one['steps_per_s'])} env steps/s, so the second "
            f"thread gave {gain:.2f}x; on this shared 2-core box that gain moves with what the neighbours "
            "run. The single-arm runs: "
            f"{', '.join(num(x) for x in single['runs_steps_per_s'])} steps/s (the median is reported). "
            f"Controllers cost {min(lone):.1f}-{max(lone):.1f} us per arm step "
            f"({min(batch):.2f}-{max(batch):.2f} us per env in a batch of 256) against the plant's "
            f"{plant['value']:.0f} us in tracking. A cold start (numba compiles every kernel both envs use) "
            f"takes {cold['process_wall_s']:.0f} s, a start from the cache {warm['process_wall_s']:.1f} s."]
    harness = [r for r in rows if r["group"] == "harness"]
    if harness:
        out += ["", "The harness as users run it, in the same run (env steps per wall second, and against "
                "the N = 256 tracking row):", "", "| workload | env steps | wall [s] | env steps/s | "
                "/ vector env |", "|---|---|---|---|---|"]
        for r in harness:
            out.append(f"| {r['name']} | {r['steps']:,} | {r['wall_s']:.1f} | {num(r['steps_per_s'])} | "
                       f"{r['ratio_to_vector_env']:.2f} |")
    if runs:
        out += ["", bench_runs(runs)]
    return "\n".join(out)


def bench_runs(runs: list[dict[str, Any]]) -> str:
    """How the targets fared over every kept ``ehagym bench`` run of the same code, day by day.

    Runs of different days ran on different machines of the same kind (the peer's own rate tells
    them apart), so each day is summarized on its own.
    """
    names = {"single_arm_over_peer": "single arm env / peer",
             "vector256_tracking_2threads_over_peer": "N = 256 tracking on 2 threads / peer",
             "vector256_random_2threads_over_kernel": "N = 256 random actions / kernel"}
    days: dict[str, list[dict[str, Any]]] = {}
    for r in sorted(runs, key=lambda r: r["meta"]["date"]):
        days.setdefault(r["meta"]["date"].split()[0], []).append(r)
    out = []
    for day, group in days.items():
        peer = [_peer_row(g["rows"])["steps_per_s"] for g in group]
        track = [_bench_row(g["rows"], group="vector", env="ehagym/HydraulicArm-v0", n_envs=256,
                            actions="tracking", threads=2)["steps_per_s"] for g in group]
        parts = []
        for key, label in names.items():
            vals = [g["done_when"][key] for g in group if key in g["done_when"]]
            held = sum(v["held"] for v in vals)
            parts.append(f"{label} {min(v['value'] for v in vals):.2f}-{max(v['value'] for v in vals):.2f} "
                         f"(target {vals[0]['target']:g}; held in {held} of {len(vals)})")
        every = sum(all(g["done_when"][k]["held"] for k in names if k in g["done_when"]) for g in group)
        runs_n = f"{len(group)} run{'s' if len(group) > 1 else ''}"
        out.append(f"{day}, {runs_n}, the peer at {min(peer):,.0f}-{max(peer):,.0f} steps/s and "
                   f"the arm's N = 256 tracking row on 2 threads at {min(track):,.0f}-{max(track):,.0f} "
                   "env steps/s: "
                   + "; ".join(parts) + f"; these three targets held together in {every} of {len(group)}.")
    fx = [r for r in sorted(runs, key=lambda r: r["meta"]["date"])
          if "single_arm_effects_over_off" in r["done_when"]]
    if fx:
        keys = ("single_arm_effects_over_off", "vector256_effects_over_off")
        listed = ", ".join(f"{r['meta']['date'][:16]} "
                           + " / ".join(f"{r['done_when'][k]['value']:.2f}" for k in keys) for r in fx)
        out.append("every bench effect on over off, run by run (single arm env / N = 256 tracking on 2 "
                   f"threads; target {fx[0]['done_when'][keys[0]]['target']:g} each): {listed}.")
    return (f"Every kept run (`benchmarks/results/bench_runs/`, {len(runs)} runs on {len(days)} days, "
            "each of the code of its date; the run above is the last one). Runs of different days ran "
            "on different machines of the same 2-core kind; a ratio moves with the peer's rate on the "
            "machine as much as with ours:"
            "\n\n" + "\n".join(f"- {o}" for o in out))

# ---- the verdict protocol -----------------------------------------------------------------------

VERDICTS = ROOT / "docs" / "results" / "verdicts"
PROTOCOL_SETTINGS = ("ideal", "encoder8bit", "bench", "bench_real")


def _mm(x: float | None) -> str:
    return "-" if x is None else f"{1e3 * x:.3g}"




def headline(files: dict[str, dict[str, Any]]) -> str:
    """One table: per pair of controllers and setting, what the ranking rule says (README)."""
    settings = [s for s in PROTOCOL_SETTINGS if s in files]
    if not settings:
        return "No verdict file yet: no controller is ranked above another."
    pairs = list(dict.fromkeys((q["a"], q["b"]) for s in settings for q in files[s]["pairs"]))
    lines = ["| pair | " + " | ".join(f"`{s}`" for s in settings) + " |",
             "|---|" + "---|" * len(settings)]
    for a, b in pairs:
        cells = []
        for s in settings:
            qs = [q for q in files[s]["pairs"] if (q["a"], q["b"]) == (a, b)]
            won = {x: sum(q["verdict"] == k for q in qs) for k, x in (("a", a), ("b", b))}
            j = next(q for q in qs if q["metric"] == "J")
            parts = [f"`{x}` ranked higher on {n} of {len(qs)}" for x, n in won.items() if n]
            cell = "; ".join(parts) if parts else "not separated"
            d, ci = j["diff_b_minus_a"], j["ci"]
            if d is not None and ci is not None and ci[0] is not None:
                cell += f" (J: B - A {d:+.3g} [{ci[0]:+.3g}, {ci[1]:+.3g}])"
            cells.append(cell)
        lines.append(f"| `{a}` (A) vs `{b}` (B) | " + " | ".join(cells) + " |")
    n = {s: len(files[s]["protocol"]["final_seeds"]) for s in settings}
    lines += ["", "Cells: on how many of the pair's metrics (J, RMS, e_max and sigma_e per arm, failure "
              "rate) the rule ranks a controller higher; J's mean paired difference over the final-test "
              "plants "
              f"({', '.join(f'{v} in `{k}`' for k, v in n.items())}) with its Holm-corrected bootstrap CI. "
              "\"Not separated\" means the CI includes zero or the restarts overlap on the selection set. "
              "Per-metric tables: `docs/results.md`."]
    return "\n".join(lines)


def _shipped(c: dict[str, Any]) -> str:
    """Where a protocol winner ships, or why it does not."""
    if c.get("promoted"):
        return f"`{c['promoted'].removeprefix('config:')}`"
    if c.get("not_promoted"):
        return f"none: {c['not_promoted']}"
    return "not promoted yet"


def protocol(files: dict[str, dict[str, Any]]) -> str:
    """The verdicts of the protocol per setting: each winner on the final test, and every pair's verdict."""
    if not files:
        return ("No verdict file yet (`docs/results/verdicts/<setting>.json`, written by `ehagym protocol`): "
                "no controller is ranked above another.")
    out = []
    for setting in [s for s in PROTOCOL_SETTINGS if s in files]:
        v = files[setting]
        p = v["protocol"]
        out += [f"**{setting}** ({p['restarts']} restarts x {p['trials_per_restart']} trials per controller, "
                f"selection on {len(p['selection_seeds'])} plants, final test on {len(p['final_seeds'])} "
                f"plants from seed {min(p['final_seeds'])}; {p['resamples']:,} paired resamples, Holm over "
                f"{p['correction']['family_size']} comparisons; `docs/results/verdicts/{setting}.json`):", "",
                "| controller | restart winners' selection J | final J | RMS (mm), upper \\| fore | "
                "e_max (mm) | failed | saturation share | TV(u) (V/s) | shipped config |",
                "|---|---|---|---|---|---|---|---|---|"]
        for name, c in v["controllers"].items():
            f = c["final"]
            sel = ", ".join(f"{r['selection_J']:.3g}" for r in c["restarts"])
            out.append(f"| `{name}` | {sel} | {f['J']:.3g} | {_mm(f['rmse'][0])} \\| {_mm(f['rmse'][1])} | "
                       f"{_mm(f['e_max'][0])} \\| {_mm(f['e_max'][1])} | {f['failed_share']:.1%} | "
                       f"{f['saturation_share'][0]:.3f} \\| {f['saturation_share'][1]:.3f} | "
                       f"{f['tv'][0]:.0f} \\| {f['tv'][1]:.0f} | {_shipped(c)} |")
        out += ["", "| pair | metric | B - A [Holm CI] | restarts separated (the better) | verdict |",
                "|---|---|---|---|---|"]
        for q in v["pairs"]:
            arm = "" if q["actuator"] is None else (" (upper arm)" if q["actuator"] == 0 else " (forearm)")
            scale = 1e3 if q["metric"] in ("rmse", "e_max", "sigma_e") else 1.0
            unit = " mm" if scale == 1e3 else ""
            ci = q["ci"]
            d = q["diff_b_minus_a"]
            diff = "-" if d is None else f"{scale * d:+.3g}{unit}"
            rng = "" if ci is None or ci[0] is None else f" [{scale * ci[0]:+.3g}, {scale * ci[1]:+.3g}]"
            verdict = (q["verdict"] if q["verdict"] == "not separated"
                       else f"`{q[q['verdict']]}` ranked higher")
            rw = q.get("restarts_winner")
            restarts = f"yes, `{q[rw]}`" if q["restarts_separated"] and rw in ("a", "b") else (
                "yes" if q["restarts_separated"] else "no")
            out.append(f"| `{q['a']}` vs `{q['b']}` | {q['metric']}{arm} | {diff}{rng} | {restarts} | "
                       f"{verdict} |")
        sep = [q for q in v["pairs"] if q["verdict"] != "not separated"]
        out += ["", f"{len(sep)} of {len(v['pairs'])} comparisons separated by the rule in `{setting}`; "
                "the others are not separated. Per pair:", ""]
        pairs: dict[tuple[str, str], list[dict[str, Any]]] = {}
        for q in v["pairs"]:
            pairs.setdefault((q["a"], q["b"]), []).append(q)
        for (a, b), qs in pairs.items():
            won = {w: sum(q["verdict"] == w for q in qs) for w in ("a", "b")}
            n = len(qs)
            ci_only = sum(q["verdict"] == "not separated" and q["ci"] is not None and q["ci"][0] is not None
                          and (q["ci"][0] > 0 or q["ci"][1] < 0) and not q["restarts_separated"] for q in qs)
            parts = [f"`{x}` ranked higher on {won[k]} of {n} metrics"
                     for k, x in (("a", a), ("b", b)) if won[k]]
            line = "; ".join(parts) if parts else f"not separated on any of the {n} metrics"
            if ci_only:
                line += (f" ({ci_only} of them with a final-test CI that excludes zero, but the restarts "
                         "overlap on the selection set)")
            out.append(f"- `{a}` vs `{b}`: {line}.")
        out.append("")
    missing = [s for s in PROTOCOL_SETTINGS if s not in files]
    if missing:
        out.append(f"No verdict yet for {', '.join(f'`{m}`' for m in missing)}: not separated, by the rule.")
    return "\n".join(out).rstrip()


def verdict_files() -> dict[str, dict[str, Any]]:
    """The committed verdict files by setting."""
    return {p.stem: json.loads(p.read_text(encoding="utf-8")) for p in sorted(VERDICTS.glob("*.json"))}


# ---- the bench_real preset: its fit on PI's row and the rows it predicts -------------------------

CALIBRATION = ROOT / "docs" / "results" / "bench_real" / "calibration.json"
EFFECTS = ROOT / "docs" / "results" / "bench_real" / "effects.json"
CAL_INDICES = ("e_max_mm", "sigma_e_mm", "mu_e_mm", "x3bar_max_bar")


def _g(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def _unit(field: str) -> str:
    """The unit of an effects field, from its description (``"... [N]"``)."""
    from ehagym.scenario.effects import EffectsConfig

    m = re.search(r"\[([^\]]+)\]", EffectsConfig.__pydantic_fields__[field].description or "")
    return m.group(1) if m and m.group(1) != "-" else ""


def _edge(v: float, box: list[float]) -> str:
    """``"; at the low / high end of its range [lo, hi]"`` if ``v`` is within 10 % (log) of an end."""
    lo, hi = box
    span = math.log(hi / lo)
    for end, name in ((lo, "low"), (hi, "high")):
        if abs(math.log(v / end)) <= 0.1 * span:
            return f"; at the {name} end of its range [{_g(lo)}, {_g(hi)}]"
    return ""


def bench_real(d: dict[str, Any]) -> str:
    """The fitted preset and, per controller, its Table II row beside the paper's with the ratios."""
    fit = d["fit"]
    free = ", ".join(f"`{k}` = {_g(d['parameters'][k])} {_unit(k)} ([{_g(a)}, {_g(b)}] within the noise"
                     f"{_edge(d['parameters'][k], fit['free'][k])})"
                     for k, (a, b) in fit["uncertainty"]["span"].items())
    tied = "".join(f" `{k}` = {_g(d['parameters'][k])} {_unit(k)} (tied: {t['ratio']:.3g} x `{t['to']}`)."
                   for k, t in fit.get("tied", {}).items())
    n_seeds, n_trials = len(fit["fit_seeds"]), fit["uncertainty"]["n_trials"]
    lines = [f"Fitted on the paper's PI row only ({n_seeds} sensor seeds, {n_trials} candidates): {free}; "
             f"residual (RMS log ratio over e_max, sigma_e, x3bar_max of both arms) {fit['residual']:.3f}, "
             f"noise {fit['noise']:.3f}.{tied} The other effects at their datasheet values: "
             + ", ".join(f"`{k}` = {_g(v)} {_unit(k)}" for k, v in fit["fixed"].items()) + ".", ""]
    rows = d.get("rows") or {}
    if not rows:
        return "\n".join(lines + ["No predicted row yet (`ehagym calibrate --stage predict`)."])
    lines += ["| controller | index | upper: sim / paper (ratio) | forearm: sim / paper (ratio) |",
              "|---|---|---|---|"]
    for lab, r in rows.items():
        col = {"pi": "pi", "qlf_dob": "qlf_dob", "blf_dsc": "blf_dsc"}[r["controller"]]
        paper = d["paper"][col]
        if "failed" in r:
            lines.append(f"| `{lab}` | - | lost: {r['failed'][0]['reason']} | |")
            continue
        for k in CAL_INDICES:
            cells = [f"{r[k][i]:.3g} / {paper[k][i]:.3g} ({_g(r['vs_paper'][k][i])})" for i in range(2)]
            lines.append(f"| `{lab}` | {k} | " + " | ".join(cells) + " |")
        lines.append(f"| `{lab}` | mean \\|log ratio\\| | {r['vs_paper']['mean_abs_log_ratio']:.3f} | |")
    lines += ["", f"Rows on {len(d['rows_seeds'])} sensor seeds the fit never saw. {d['rows_note']}."]
    return "\n".join(lines)


def bench_real_rows(d: dict[str, Any]) -> str:
    """README: per controller its ``bench_real`` e_max beside the paper's and the mean |log ratio|."""
    rows = d.get("rows") or {}
    if not rows:
        return "No predicted row yet (`ehagym calibrate --stage predict`)."
    lines = ["| controller | config | e_max upper / fore [mm] | paper [mm] | mean \\|log(sim / paper)\\| |",
             "|---|---|---|---|---|"]
    for lab, r in rows.items():
        paper = d["paper"][r["controller"]]["e_max_mm"]
        role = "fitted on" if r["controller"] == "pi" else "predicted"
        if "failed" in r:
            lines.append(f"| `{lab}` ({role}) | `{r['config']}` | lost: {r['failed'][0]['reason']} | "
                         f"{paper[0]:.3g} / {paper[1]:.3g} | - |")
            continue
        e = r["e_max_mm"]
        lines.append(f"| `{lab}` ({role}) | `{r['config']}` | {e[0]:.3g} / {e[1]:.3g} | {paper[0]:.3g} / "
                     f"{paper[1]:.3g} | {r['vs_paper']['mean_abs_log_ratio']:.3f} |")
    lines += ["", "Mean over e_max, sigma_e and x3bar_max of both arms, on sensor seeds the fit never saw; "
              "the full rows, the fit and its uncertainty: `docs/results.md`."]
    return "\n".join(lines)


def effects(d: dict[str, Any]) -> str:
    """What each bench effect does to each law (``docs/controllers.md``)."""
    from ehagym.evaluation import effects_table

    return (effects_table.markdown(d) + "\n\n"
            "Each cell: the RMS tracking error (mean of both arms) with that effect off minus with the whole "
            f"`bench_real` preset, paired over {len(d['plants'])} feasible `paper_bounds` plants "
            f"({d['episode_length']} s episodes, bench sensors), with its 95 % bootstrap CI; negative: the "
            "effect costs the law that much. Figure: `docs/img/bench_real_effects.png`.")


# ---- the README ---------------------------------------------------------------------------------


def blocks() -> dict[str, Callable[[], str]]:
    """Every generated block: name -> function returning its Markdown."""
    t2 = json.loads(TABLE2.read_text(encoding="utf-8"))
    out: dict[str, Callable[[], str]] = {
        "reproduction": lambda: reproduction(t2),
        "verdicts": lambda: verdicts(t2),
        "rl": lambda: rl([json.loads(p.read_text(encoding="utf-8")) for p in RL_PAIRED]),
        "tuning": lambda: tuning(tuning_studies()),
        "rl_bench": lambda: rl_bench(json.loads(RL_BENCH.read_text(encoding="utf-8"))),
        "rl_grid": lambda: rl_grid(json.loads(RL_GRID.read_text(encoding="utf-8"))),
        "rl_train": rl_train,
        "protocol": lambda: protocol(verdict_files()),
        "headline": lambda: headline(verdict_files()),
        "calibration": lambda: bench_real(json.loads(CALIBRATION.read_text(encoding="utf-8"))),
        "bench_real": lambda: bench_real_rows(json.loads(CALIBRATION.read_text(encoding="utf-8"))),
        "effects": lambda: effects(json.loads(EFFECTS.read_text(encoding="utf-8"))),

        "speed": lambda: speed(json.loads(BENCH.read_text(encoding="utf-8")),
                               [json.loads(p.read_text(encoding="utf-8"))
                                for p in sorted(BENCH_RUNS.glob("*.json"))]),
    }
    for name in RANDOMIZED:
        out[name] = lambda name=name: randomized(name)
    return out


def render(text: str, names: tuple[str, ...] | None = None) -> str:
    """Return ``text`` with every generated block (or the blocks ``names``) rewritten.

    Raises
    ------
    ValueError
        If a block has no end marker, or a known block is missing from ``text``.
    """
    gen = blocks()
    for name, fn in gen.items():
        if (names is not None and name not in names) or (names is None and name in DOC_ONLY + README_BLOCKS):
            continue
        pat = re.compile(rf"(<!-- claims:{name} -->\n)(.*?)(<!-- /claims:{name} -->)", re.S)
        if not pat.search(text):
            raise ValueError(f"README has no block <!-- claims:{name} --> ... <!-- /claims:{name} -->")
        body = fn()
        text = pat.sub(lambda m, body=body: m.group(1) + body + "\n" + m.group(3), text)
    return text


def main(argv: list[str] | None = None) -> int:
    """Rewrite (or with ``--check`` verify) the generated blocks of the README and of :data:`DOCS`."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 if a document differs")
    p.add_argument("--readme", type=Path, default=None, help="only this README (every README block)")
    p.add_argument("--doc", type=Path, default=None,
                   help="only this document (the blocks of docs/controllers.md, see DOCS)")
    args = p.parse_args(argv)
    if args.readme is not None:
        files: list[tuple[Path, tuple[str, ...] | None]] = [(args.readme, README_BLOCKS)]
    elif args.doc is not None:
        same = [names for path, names in DOCS.items() if path.name == args.doc.name]
        if args.doc.name == RESULTS_DOC.name:
            same = [None]
        files = [(args.doc, same[0] if same else next(iter(DOCS.values())))]
    else:
        files = [(README, README_BLOCKS), (RESULTS_DOC, None), *DOCS.items()]
    rc = 0
    for path, names in files:
        old = path.read_text(encoding="utf-8")
        new = render(old, names)
        if args.check:
            if new != old:
                import difflib

                sys.stdout.writelines(difflib.unified_diff(
                    old.splitlines(True), new.splitlines(True), f"{path.name} (committed)",
                    f"{path.name} (from the data)"))
                rc = 1
        else:
            path.write_text(new, encoding="utf-8")
    return rc


if __name__ == "__main__":
    sys.exit(main())
