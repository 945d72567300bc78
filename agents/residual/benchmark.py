"""Benchmark residual policies against their base controllers on the same held-out episodes.

``python -m agents.residual.benchmark`` runs :func:`ehagym.evaluation.runner.evaluate` (the same
harness as ``ehagym evaluate``) on ``--episodes`` randomized ``ehagym/HydraulicArm-v0`` episodes
(seeds ``--seed ...``, checked disjoint from every model's training and EvalCallback seeds) and on
the paper's nominal scenario, then tabulates the **paired** change of each residual against its
base controller, seed by seed: mean difference with a 95 % bootstrap CI, and the relative change.
A CI that excludes zero is a measured effect; one that straddles zero is not.

No torch import here (the models are loaded by the harness's ``residual:PATH`` controllers).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ehagym.evaluation.metrics import METRICS
from ehagym.evaluation.paired import PAIRED_METRICS, paired_table
from ehagym.evaluation.seeds import check_disjoint

__all__ = ["PAIRED_METRICS", "check_benchmark_seeds", "model_markdown", "paired_markdown", "paired_table",
           "run_benchmark"]



def paired_markdown(rows: Sequence[dict[str, Any]], title: str = "") -> str:
    """Markdown table of :func:`paired_table` rows (display units of each metric)."""
    lines = [title, ""] if title else []
    lines += [
        "| candidate | vs | actuator | metric | n | reference | candidate | change [95 % CI] | relative "
        "| median change | lower on |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        spec = METRICS[r["metric"]]
        k = spec.display_scale

        def f(x: float, k: float = k) -> str:
            return "nan" if not math.isfinite(x) else f"{x * k:.4g}"

        rel = "-" if not math.isfinite(r["rel_change"]) else f"{100 * r['rel_change']:+.1f} %"
        star = " *" if r["significant"] else ""
        lines.append(
            f"| {r['candidate']} | {r['reference']} | {r['actuator']} | {r['metric']} ({spec.display_unit}) "
            f"| {r['n']} | {f(r['reference_mean'])} | {f(r['candidate_mean'])} "
            f"| {f(r['diff_mean'])} [{f(r['ci_low'])}, {f(r['ci_high'])}]{star} | {rel} "
            f"| {f(r['diff_median'])} | {r['n_lower']}/{r['n']} |"
        )
    lines += ["", "Means over the seeds both controllers finished (feasible episodes); `*`: the 95 % "
              "bootstrap CI of the mean paired difference excludes zero; *lower on*: seeds where the "
              "candidate's value is lower (for every metric here, lower is better)."]
    return "\n".join(lines)


def model_markdown(paired: dict[str, Any], candidate: str) -> str:
    """The rows of ``paired.json`` (as written by :func:`run_benchmark`) that concern ``candidate``."""
    out = []
    for scen, d in paired.items():
        rows = [r for r in d["paired"] if r["candidate"] == candidate]
        if rows:
            out.append(paired_markdown(rows, f"### {scen}: {d['n_episodes']} episode(s), seeds "
                                             f"{d['seeds'][0]}-{d['seeds'][1]}, env {d['env_kwargs']}"))
    return "\n\n".join(out) + "\n"


def check_benchmark_seeds(models: Sequence[str], seeds: Sequence[int]) -> None:
    """Raise :class:`ValueError` if ``seeds`` overlap a model's training or EvalCallback seeds."""
    from agents.residual.controller import config_of

    for path in models:
        t = config_of(path).train
        check_disjoint(**{"benchmark seeds": list(seeds), f"{path} train_seeds": t.train_seed_set})
        check_disjoint(**{"benchmark seeds": list(seeds), f"{path} eval_seeds": t.eval_seed_list})


def run_benchmark(
    pairs: Sequence[tuple[str, str]],
    extra: Sequence[str],
    out: str | Path,
    episodes: int = 100,
    seed: int = 0,
    episode_length: float = 3.0,
    workers: int | None = 2,
    nominal: bool = True,
    resume: bool = True,
) -> dict[str, Any]:
    """Evaluate ``pairs`` (``(residual:PATH, base)``) and ``extra`` controllers; write the tables.

    Writes ``out/randomized/`` and ``out/nominal/`` (the harness's files) and ``out/paired.json`` /
    ``out/paired.md``. With ``resume`` the episodes already in ``out`` made by the same controller
    and settings are reused (e.g. the base controllers' from an earlier ``ehagym evaluate`` into
    ``out/randomized`` with the same env kwargs).
    """
    from ehagym.evaluation.runner import evaluate

    out = Path(out)
    seeds = list(range(seed, seed + episodes))
    models = [c for c in [*(p[0] for p in pairs), *extra] if c.startswith("residual:")]
    check_benchmark_seeds([m.split(":", 1)[1] for m in models], seeds)
    ctrls = list(dict.fromkeys([x for p in pairs for x in (p[1], p[0])] + list(extra)))
    res = {}
    scen: dict[str, tuple[dict[str, Any], list[int]]] = {
        "randomized": ({"randomize": True, "episode_length": episode_length}, seeds)}
    if nominal:
        scen["nominal"] = ({"randomize": False, "reference": "paper", "tip_load": None,
                            "episode_length": 10.0}, [0])
    md = []
    payload: dict[str, Any] = {}
    for name, (kw, sd) in scen.items():
        r = evaluate(ctrls, "ehagym/HydraulicArm-v0", sd, env_kwargs=kw, workers=workers,
                     out=out / name, resume=resume, progress=False)
        r.save(out / name)
        res[name] = r
        rows = paired_table(r, pairs)
        payload[name] = {"env_kwargs": kw, "seeds": [sd[0], sd[-1]], "n_episodes": len(sd), "paired": rows,
                         "summary": {k: v.as_dict() for k, v in r.summaries.items()}}
        md.append(paired_markdown(rows, f"## {name}: {len(sd)} episode(s), env {kw}"))
        md.append(r.to_markdown(["rmse", "e_max", "z1_violation_fraction", "x3bar_violation_fraction",
                                 "u_total_variation"]))
    out.mkdir(parents=True, exist_ok=True)
    (out / "paired.json").write_text(json.dumps(payload, indent=1, default=float), encoding="utf-8")
    (out / "paired.md").write_text("\n\n".join(md) + "\n", encoding="utf-8")
    return {"results": res, "paired": payload, "markdown": out / "paired.md"}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m agents.residual.benchmark``."""
    p = argparse.ArgumentParser(prog="python -m agents.residual.benchmark",
                                description=(__doc__ or "").split("\n")[0])
    p.add_argument("--pair", action="append", default=[], metavar="RESIDUAL=BASE",
                   help="residual:PATH=base_name to compare (repeatable)")
    p.add_argument("--extra", action="append", default=[], help="further controllers (repeatable)")
    p.add_argument("--out", default="results/rl")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episode-length", type=float, default=3.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--no-nominal", action="store_true")
    a = p.parse_args(argv)
    pairs = [tuple(x.rsplit("=", 1)) for x in a.pair]
    r = run_benchmark(pairs, a.extra, a.out, a.episodes, a.seed, a.episode_length, a.workers,
                      not a.no_nominal)
    print(Path(r["markdown"]).read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
