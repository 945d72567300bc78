"""Residual RL in the bench setting: model choice on validation seeds, the PI trade-off grid, the
paired benchmark, the seed figure, the batched-VecEnv speed and the models' READMEs.

The training runs are ``ehagym train --config configs/rl/bench/<name>.yaml`` into ``runs/bench/``
(:data:`RUNS`, the commands are in each model's README); this script reads them::

    python benchmarks/residual_bench.py select     # validation seeds -> models/<name>/, validation_bench.json
    python benchmarks/residual_bench.py seeds      # SAC on BLF-DSC: 3 training seeds, mean and spread
    python benchmarks/residual_bench.py grid       # PI base: residual scale x tv_weight -> grid_pi_bench.json
    python benchmarks/residual_bench.py paired     # 100 held-out episodes -> paired_bench.json / .md
    python benchmarks/residual_bench.py speed      # batched VecEnv vs DummyVecEnv -> vecenv_speed_bench.json
    python benchmarks/residual_bench.py readme     # models/<name>/README.md from the JSON above

Seeds: the models are chosen on :data:`VALIDATION_SEEDS` (entry ``rl_validation`` of
:data:`ehagym.evaluation.seeds.EVALUATION_SEEDS`, apart from EvalCallback's first ten), the paired
benchmark runs on :data:`BENCH_SEEDS` (``rl_paired_bench``); both are checked disjoint from every
model's training seeds, and from each other, before anything runs. Every episode goes through the
evaluation harness (:func:`ehagym.evaluation.runner.evaluate`, the controllers ``residual:PATH``).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.residual.benchmark import check_benchmark_seeds, paired_markdown
from agents.residual.config import load_config
from agents.residual.controller import config_of
from agents.residual.train import check_registry_disjoint
from agents.residual.wrapper import resolve_base_config
from ehagym.evaluation.paired import paired_table
from ehagym.evaluation.runner import evaluate
from ehagym.evaluation.seeds import EVALUATION_SEEDS, check_disjoint

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs" / "bench"
MODELS = ROOT / "models"
BENCH_JSON = MODELS / "benchmark"
CONFIGS = ROOT / "configs" / "rl" / "bench"
ENV_ID = "ehagym/HydraulicArm-v0"
#: committed model -> (training config in configs/rl/bench, training runs in runs/bench)
GROUPS: dict[str, tuple[str, tuple[str, ...]]] = {
    "residual_pi_sac_bench": ("residual_pi_sac", ("residual_pi_sac_300k", "residual_pi_sac")),
    "residual_blf_dsc_sac_bench": (
        "residual_blf_dsc_sac",
        tuple(f"residual_blf_dsc_sac_s{s}" for s in range(3)),
    ),
    "residual_blf_dsc_td3_bench": ("residual_blf_dsc_td3", ("residual_blf_dsc_td3",)),
    "residual_blf_dsc_ppo_bench": ("residual_blf_dsc_ppo", ("residual_blf_dsc_ppo",)),
}
#: how a candidate run differs from its group's config
RUN_NOTES = {
    "residual_pi_sac": "the same config stopped at 100 000 decisions (`--set train.total_timesteps=100000 "
    "--set train.eval_freq=10000 --set train.checkpoint_freq=50000 "
    "--set train.out=runs/bench/residual_pi_sac`)"
}
#: runs kept as evidence, not as candidates: run -> what they show; the run is
#: ``ehagym train --config configs/rl/bench/residual_blf_dsc_sac.yaml --set residual.tv_weight=0.01
#: --set train.seed=0 --set train.out=runs/bench/diag_blf_dsc_sac_tv0.01_s0``
DIAGNOSTICS = {
    "diag_blf_dsc_sac_tv0.01_s0": "SAC on BLF-DSC with tv_weight 0.01 (the PI config's weight), seed 0, "
    "100k decisions; scored with tv_weight 2e-4"
}
#: validation seeds of the model choice and of the grid (rl_validation, after EvalCallback's ten)
VALIDATION_SEEDS = range(50_010, 50_030)
#: held-out seeds of the paired benchmark (rl_paired_bench)
BENCH_SEEDS = range(8000, 8100)
#: the analytic controllers of the paired benchmark: those with a bench config shipped by the verdict
#: protocol (``controllers/tuned/bench/<name>.yaml``); the residual bases are among them
ANALYTIC = ("pi", "blf_dsc")
#: analytic controllers without a shipped bench config; the protocol's verdict file says why
LEFT_OUT = ("qlf_dob",)
VERDICT = ROOT / "docs" / "results" / "verdicts" / "bench.json"
#: the PI trade-off grid: residual scale x tv_weight, 30k decisions each; each point is
#: ``ehagym train --config configs/rl/bench/residual_pi_sac.yaml --set residual.scale=SCALE
#: --set residual.tv_weight=TV --set train.total_timesteps=30000
#: --set train.out=runs/bench/grid_pi_sSCALE_tvTV``
GRID_SCALES = (0.05, 0.1, 0.2)
GRID_TV = (0.0, 0.01)


def bench_env_kwargs() -> dict[str, Any]:
    """The env of every bench config (they must agree)."""
    kws = {
        json.dumps(load_config(CONFIGS / f"{c}.yaml").env["kwargs"], sort_keys=True)
        for c, _ in GROUPS.values()
    }
    if len(kws) != 1:
        raise ValueError(f"the bench configs disagree on the env: {sorted(kws)}")
    return json.loads(kws.pop())


def base_configs() -> dict[str, dict[str, Any]]:
    """The bench-tuned configs of the analytic controllers (``controllers/tuned/bench/<name>.yaml``)."""
    return {n: resolve_base_config(f"controllers/tuned/bench/{n}.yaml", n)[1] for n in ANALYTIC}


def left_out() -> dict[str, str]:
    """Why each of :data:`LEFT_OUT` has no bench config: the verdict file's ``not_promoted`` reason."""
    ctrls = json.loads(VERDICT.read_text(encoding="utf-8"))["controllers"]
    return {n: ctrls[n]["not_promoted"] for n in LEFT_OUT}


def check_seeds(paths: list[str]) -> None:
    """Validation and benchmark seeds: registered, disjoint from each other and from the models' training."""
    check_disjoint(validation=VALIDATION_SEEDS, benchmark=BENCH_SEEDS)
    assert set(BENCH_SEEDS) <= set(EVALUATION_SEEDS["rl_paired_bench"])
    assert set(VALIDATION_SEEDS) <= set(EVALUATION_SEEDS["rl_validation"])
    for p in paths:
        t = config_of(p).train
        check_registry_disjoint(t.train_seed_set, t.eval_seed_list)
        check_disjoint(**{f"{p} train_seeds": t.train_seed_set, "validation seeds": VALIDATION_SEEDS})
    check_benchmark_seeds(paths, list(BENCH_SEEDS))


def _evaluate(ctrls: list[str], seeds: range, out: Path, workers: int) -> Any:
    cfgs = {n: c for n, c in base_configs().items() if n in ctrls}
    r = evaluate(
        ctrls,
        ENV_ID,
        seeds,
        env_kwargs=bench_env_kwargs(),
        controller_configs=cfgs,
        workers=workers,
        out=out,
        resume=True,
        progress=False,
    )
    r.save(out)
    return r


def _rel(p: Path) -> str:
    return p.relative_to(ROOT).as_posix()


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=float) + "\n", encoding="utf-8")
    tmp.replace(path)


def validation_score(result: Any, labels: list[str], base: str, tv_weight: float) -> list[dict[str, Any]]:
    """Per candidate: failures on the validation seeds, and on the seeds every candidate and the base
    finish (feasible), the mean RMS error [mm], the mean TV(u) [V/s] and the score
    ``RMS + tv_weight * 1 mm * TV`` (the reward's exchange rate of chatter against tracking, mm).
    Lower is better; fewer failures first."""
    by = {(e.controller, e.seed): e for e in result.episodes}
    common = [
        s
        for s in result.seeds
        if by[(base, s)].feasible and all(by[(c, s)].status == "ok" for c in [*labels, base])
    ]
    rows = []
    for c in [*labels, base]:
        rms = float(np.mean([np.mean([a.rmse for a in by[(c, s)].actuators]) for s in common])) * 1e3
        tv = float(np.mean([np.mean([a.u_total_variation for a in by[(c, s)].actuators]) for s in common]))
        rows.append(
            {
                "controller": c,
                "n_failed": sum(by[(c, s)].status != "ok" for s in result.seeds),
                "n_common": len(common),
                "rmse_mm": rms,
                "tv_V_per_s": tv,
                "score_mm": rms + tv_weight * tv,
            }
        )
    return rows


# ---- select --------------------------------------------------------------------------------------
def _candidates(runs: tuple[str, ...]) -> list[tuple[str, Path]]:
    out = []
    for r in runs:
        d = RUNS / r
        if not (d / "train_info.json").is_file():
            raise FileNotFoundError(f"run {d} has not finished (no train_info.json)")
        out.append((f"residual:{_rel(d)}", d))
        if (d / "best" / "best_model.zip").is_file():
            out.append((f"residual:{_rel(d / 'best')}", d / "best"))
    return out


def select(workers: int) -> dict[str, Any]:
    """Choose each committed model on the validation seeds; copy it to ``models/<name>/``."""
    cands = {name: _candidates(runs) for name, (_, runs) in GROUPS.items()}
    check_seeds([lab.split(":", 1)[1] for cs in cands.values() for lab, _ in cs])
    labels = [lab for cs in cands.values() for lab, _ in cs]
    diag = [f"residual:{_rel(RUNS / r)}" for r in DIAGNOSTICS if (RUNS / r / "train_info.json").is_file()]
    check_seeds([lab.split(":", 1)[1] for lab in diag])
    bases = sorted({load_config(CONFIGS / f"{c}.yaml").residual.base for c, _ in GROUPS.values()})
    res = _evaluate(
        [*bases, *labels, *diag], VALIDATION_SEEDS, ROOT / "results" / "rl_bench" / "validation", workers
    )
    report: dict[str, Any] = {
        "seeds": [VALIDATION_SEEDS[0], VALIDATION_SEEDS[-1]],
        "env_kwargs": bench_env_kwargs(),
        "models": {},
    }
    for name, (cfg_name, _) in GROUPS.items():
        cfg = load_config(CONFIGS / f"{cfg_name}.yaml")
        rows = validation_score(
            res, [lab for lab, _ in cands[name]], cfg.residual.base, cfg.residual.tv_weight
        )
        for r in rows[:-1]:
            run = dict(cands[name])[r["controller"]]
            run = run.parent if run.name == "best" else run
            info = json.loads((run / "train_info.json").read_text(encoding="utf-8"))
            r["decisions"] = info["num_timesteps"]
        best = min(rows[:-1], key=lambda r: (r["n_failed"], r["score_mm"]))
        src = dict(cands[name])[best["controller"]]
        report["models"][name] = {"candidates": rows, "chosen": best["controller"], "base": cfg.residual.base}
        _copy_model(src, MODELS / name, best["controller"])
    report["diagnostics"] = {
        lab: {"note": DIAGNOSTICS[lab.split("/")[-1]], "rows": validation_score(res, [lab], "blf_dsc", 2e-4)}
        for lab in diag
    }
    _write_json(BENCH_JSON / "validation_bench.json", report)
    return report


def _copy_model(src: Path, dst: Path, label: str) -> None:
    run = src.parent if src.name == "best" else src
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src / ("best_model.zip" if src.name == "best" else "model.zip"), dst / "model.zip")
    shutil.copyfile(src / "vecnormalize.pkl", dst / "vecnormalize.pkl")
    shutil.copyfile(run / "config.yaml", dst / "config.yaml")
    shutil.copyfile(run / "learning_curve.png", dst / "learning_curve.png")
    info = json.loads((run / "train_info.json").read_text(encoding="utf-8"))
    info["run"] = _rel(run)
    info["committed"] = (
        "EvalCallback's best (best/best_model.zip)" if src.name == "best" else "the final model"
    )
    info["chosen_on"] = f"validation seeds {VALIDATION_SEEDS[0]}-{VALIDATION_SEEDS[-1]} ({label})"
    info["decisions"] = info["num_timesteps"]
    _write_json(dst / "train_info.json", info)


# ---- seeds figure ---------------------------------------------------------------------------------
def seeds_figure() -> Path:
    """SAC on BLF-DSC: EvalCallback return of the three training seeds, their mean and min-max."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = GROUPS["residual_blf_dsc_sac_bench"][1]
    curves = []
    for r in runs:
        d = np.load(RUNS / r / "eval" / "evaluations.npz")
        curves.append((d["timesteps"], d["results"].mean(axis=1)))
    base = _base_return("residual_blf_dsc_sac")
    # decision 0: the untrained policy outputs a = 0 exactly (zero_init_mean), i.e. the base's return
    curves = [(np.r_[0, t], np.r_[base, y]) for t, y in curves]
    n = min(len(c[0]) for c in curves)
    t = curves[0][0][:n]
    y = np.array([c[1][:n] for c in curves])
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for r, (tt, yy) in zip(runs, curves, strict=True):
        ax.plot(tt, yy, "-", lw=0.8, alpha=0.6, label=r.rsplit("_", 1)[-1])
    ax.plot(t, y.mean(axis=0), "k-", lw=2, label="mean of 3 seeds")
    ax.fill_between(t, y.min(axis=0), y.max(axis=0), color="k", alpha=0.15, label="min-max")
    ax.axhline(base, color="tab:red", ls="--", label="BLF-DSC alone (a = 0)")
    ax.set_xlabel("decisions")
    ax.set_ylabel("episode return, 10 validation seeds")
    ax.legend(fontsize=8)
    ax.set_title("residual SAC on BLF-DSC, bench setting")
    fig.tight_layout()
    out = MODELS / "residual_blf_dsc_sac_bench" / "learning_curve_seeds.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    info = {
        "runs": list(runs),
        "timesteps": t.tolist(),
        "mean_return": y.mean(axis=0).tolist(),
        "min_return": y.min(axis=0).tolist(),
        "max_return": y.max(axis=0).tolist(),
        "per_seed": {r: c[1].tolist() for r, c in zip(runs, curves, strict=True)},
        "base_return": base,
        "wall_time_s": {
            r: json.loads((RUNS / r / "train_info.json").read_text())["wall_time_s"] for r in runs
        },
    }
    _write_json(MODELS / "residual_blf_dsc_sac_bench" / "seeds.json", info)
    return out


def _base_return(cfg_name: str) -> float:
    """Mean return of the base controller alone (residual 0) on EvalCallback's seeds."""
    from agents.residual.vec import make_vec_env

    cfg = load_config(CONFIGS / f"{cfg_name}.yaml")
    rets = []
    for s in cfg.train.eval_seed_list:
        v = make_vec_env(
            cfg.env["id"],
            1,
            base=cfg.residual.base,
            env_kwargs=cfg.env["kwargs"],
            residual_kwargs=cfg.residual,
            seeds=[s],
            cycle=True,
        )
        v.reset()
        total, done = 0.0, False
        while not done:
            _, r, d, _ = v.step(np.zeros((1, v.action_space.shape[0]), np.float32))
            total, done = total + float(r[0]), bool(d[0])
        v.close()
        rets.append(total)
    return float(np.mean(rets))


# ---- grid -----------------------------------------------------------------------------------------
def grid_runs() -> list[tuple[float, float, Path]]:
    return [(sc, tv, RUNS / f"grid_pi_s{sc}_tv{tv}") for sc in GRID_SCALES for tv in GRID_TV]


def grid(workers: int) -> dict[str, Any]:
    """The PI trade-off grid on the validation seeds: paired RMS and TV(u) change against PI."""
    runs = grid_runs()
    labels = [f"residual:{_rel(p)}" for _, _, p in runs]
    check_seeds([lab.split(":", 1)[1] for lab in labels])
    res = _evaluate(["pi", *labels], VALIDATION_SEEDS, ROOT / "results" / "rl_bench" / "grid", workers)
    rows = paired_table(res, [(lab, "pi") for lab in labels], metrics=("rmse", "e_max", "u_total_variation"))
    points = []
    for (sc, tv, p), lab in zip(runs, labels, strict=True):
        mine = {(r["metric"], r["actuator"]): r for r in rows if r["candidate"] == lab}
        info = json.loads((p / "train_info.json").read_text(encoding="utf-8"))
        points.append(
            {
                "scale": sc,
                "tv_weight": tv,
                "run": _rel(p),
                "decisions": info["num_timesteps"],
                "wall_time_s": info["wall_time_s"],
                "paired": list(mine.values()),
            }
        )
    data = {
        "seeds": [VALIDATION_SEEDS[0], VALIDATION_SEEDS[-1]],
        "env_kwargs": bench_env_kwargs(),
        "base": "pi",
        "base_config": load_config(CONFIGS / "residual_pi_sac.yaml").residual.base_config,
        "points": points,
    }
    _write_json(BENCH_JSON / "grid_pi_bench.json", data)
    _grid_figure(data)
    return data


def _grid_figure(data: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for i, ax in enumerate(axes):
        for p in data["points"]:
            r = {x["metric"]: x for x in p["paired"] if x["actuator"] == i}
            x, y = r["u_total_variation"]["diff_mean"], 1e3 * r["rmse"]["diff_mean"]
            ax.errorbar(
                x,
                y,
                yerr=[[y - 1e3 * r["rmse"]["ci_low"]], [1e3 * r["rmse"]["ci_high"] - y]],
                xerr=[[x - r["u_total_variation"]["ci_low"]], [r["u_total_variation"]["ci_high"] - x]],
                fmt="o" if p["tv_weight"] == 0 else "s",
                capsize=2,
                label=f"scale {p['scale']}, tv {p['tv_weight']}",
            )
        ax.axhline(0, color="k", lw=0.5)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("TV(u) change against PI (V/s)")
        ax.set_title(["upper arm", "forearm"][i])
    axes[0].set_ylabel("RMS error change against PI (mm)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    out = ROOT / "docs" / "img" / "rl_grid_pi_bench.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)


# ---- paired benchmark -------------------------------------------------------------------------------
def paired(workers: int) -> dict[str, Any]:
    """Analytic controllers and the four residual models on the 100 held-out bench episodes."""
    models = [f"models/{n}" for n in GROUPS]
    check_seeds(models)
    pairs = []
    for n in GROUPS:
        cfg = config_of(f"models/{n}")
        assert cfg.residual.base_config == f"controllers/tuned/bench/{cfg.residual.base}.yaml"
        pairs.append((f"residual:models/{n}", cfg.residual.base))
    ctrls = [*ANALYTIC, *(p[0] for p in pairs)]
    t0 = time.perf_counter()
    res = _evaluate(ctrls, BENCH_SEEDS, ROOT / "results" / "rl_bench" / "paired", workers)
    rows = paired_table(res, pairs)
    data = {
        "env_id": ENV_ID,
        "env_kwargs": bench_env_kwargs(),
        "seeds": [BENCH_SEEDS[0], BENCH_SEEDS[-1]],
        "n_episodes": len(BENCH_SEEDS),
        "transient_s": res.transient,
        "base_configs": {n: f"controllers/tuned/bench/{n}.yaml" for n in ANALYTIC},
        "left_out": {n: {"verdict": _rel(VERDICT), "not_promoted": why} for n, why in left_out().items()},
        "pairs": [list(p) for p in pairs],
        "paired": rows,
        "failure_rates": {c: _failures(res, c) for c in ctrls},
        "failure_change": [_failure_change(res, c, r) for c, r in pairs],
        "summary": {c: _summary(res, c) for c in ctrls},
        "wall_time_s": time.perf_counter() - t0,
    }
    _write_json(BENCH_JSON / "paired_bench.json", data)
    md = [
        paired_markdown(
            rows,
            f"## bench: {len(BENCH_SEEDS)} held-out episodes, seeds {BENCH_SEEDS[0]}-"
            f"{BENCH_SEEDS[-1]}, env {data['env_kwargs']}",
        ),
        res.to_markdown(["rmse", "e_max", "u_total_variation"]),
    ]
    (BENCH_JSON / "paired_bench.md").write_text("\n\n".join(md) + "\n", encoding="utf-8")
    return data


def _failures(res: Any, c: str) -> dict[str, Any]:
    eps = [e for e in res.episodes if e.controller == c]
    feas = [e for e in eps if e.feasible]
    return {
        "n": len(eps),
        "n_feasible": len(feas),
        "failed": sum(e.status != "ok" for e in eps),
        "failed_feasible": sum(e.status != "ok" for e in feas),
        "failure_rate_feasible": (sum(e.status != "ok" for e in feas) / len(feas)) if feas else math.nan,
        "failed_seeds": [e.seed for e in eps if e.status != "ok"],
    }


def _failure_change(res: Any, cand: str, ref: str) -> dict[str, Any]:
    """Paired change of the failure rate over the feasible episodes: mean of ``failed_c - failed_r``
    per seed, with its 95 % bootstrap CI."""
    from ehagym.evaluation.stats import bootstrap_ci

    by = {(e.controller, e.seed): e for e in res.episodes}
    seeds = [s for s in res.seeds if by[(ref, s)].feasible]
    d = np.array([float(by[(cand, s)].status != "ok") - float(by[(ref, s)].status != "ok") for s in seeds])
    lo, hi = bootstrap_ci(d, seed=0) if d.size else (math.nan, math.nan)
    rate_r = float(np.mean([by[(ref, s)].status != "ok" for s in seeds])) if seeds else math.nan
    return {
        "candidate": cand,
        "reference": ref,
        "n": len(seeds),
        "reference_rate": rate_r,
        "candidate_rate": rate_r + float(d.mean()) if d.size else math.nan,
        "diff_mean": float(d.mean()) if d.size else math.nan,
        "ci_low": lo,
        "ci_high": hi,
        "significant": bool(d.size > 1 and (lo > 0.0 or hi < 0.0)),
    }


def _summary(res: Any, c: str) -> dict[str, Any]:
    """Per actuator: mean [95 % CI] of RMS, e_max and TV(u) over the feasible episodes it finished."""
    s = res.summaries[c].as_dict()
    out = {}
    for i, act in enumerate(s["feasible"]["actuators"]):
        out[str(i)] = {
            m: {k: act[m][k] for k in ("mean", "ci_low", "ci_high", "n")}
            for m in ("rmse", "e_max", "u_total_variation")
        }
    return out


# ---- speed ----------------------------------------------------------------------------------------
#: speed runs: training config -> JSON
SPEED = {
    "residual_blf_dsc_sac": "vecenv_speed_bench.json",
    "residual_blf_dsc_ppo": "vecenv_speed_bench_ppo.json",
}


def speed(decisions: int, repeats: int, config: str = "residual_blf_dsc_sac") -> dict[str, Any]:
    """``ehagym train`` of a bench config, batched and not, alternating (same machine load)."""
    import os

    from agents.residual.train import train

    rows = []
    for k in range(repeats):
        for batched in (True, False):
            cfg = load_config(
                CONFIGS / f"{config}.yaml",
                [
                    f"train.total_timesteps={decisions}",
                    f"train.batched={str(batched).lower()}",
                    f"train.out=runs/bench/speed_{config}_{'b' if batched else 'd'}{k}",
                    f"train.eval_freq={10 * decisions}",
                    f"train.checkpoint_freq={10 * decisions}",
                ],
            )
            load = os.getloadavg()[0]
            r = train(cfg, overwrite=True)  # the speed runs' folders are scratch
            rows.append(
                {
                    "batched": batched,
                    "repeat": k,
                    "decisions": r["num_timesteps"],
                    "wall_s": r["wall_time_s"],
                    "cpu_s": r["cpu_time_s"],
                    "decisions_per_s": r["decisions_per_s"],
                    "decisions_per_cpu_s": r["decisions_per_cpu_s"],
                    "load_avg_1min_at_start": load,
                }
            )
            print(json.dumps(rows[-1]), flush=True)

    def med(b: bool, k: str) -> float:
        return float(np.median([r[k] for r in rows if r["batched"] is b]))

    data = {
        "config": f"configs/rl/bench/{config}.yaml",
        "n_envs": load_config(CONFIGS / f"{config}.yaml").train.n_envs,
        "runs": rows,
        "median_decisions_per_s": {
            "batched": med(True, "decisions_per_s"),
            "dummy": med(False, "decisions_per_s"),
        },
        "median_decisions_per_cpu_s": {
            "batched": med(True, "decisions_per_cpu_s"),
            "dummy": med(False, "decisions_per_cpu_s"),
        },
    }
    data["speedup_wall"] = data["median_decisions_per_s"]["batched"] / data["median_decisions_per_s"]["dummy"]
    data["speedup_cpu"] = (
        data["median_decisions_per_cpu_s"]["batched"] / data["median_decisions_per_cpu_s"]["dummy"]
    )
    _write_json(BENCH_JSON / SPEED[config], data)
    return data


# ---- model READMEs ------------------------------------------------------------------------------------
def readmes() -> None:
    """``models/<name>/README.md`` from the config, train_info.json, validation and paired JSON."""
    val = json.loads((BENCH_JSON / "validation_bench.json").read_text(encoding="utf-8"))
    pb = json.loads((BENCH_JSON / "paired_bench.json").read_text(encoding="utf-8"))
    for name, (cfg_name, runs) in GROUPS.items():
        d = MODELS / name
        info = json.loads((d / "train_info.json").read_text(encoding="utf-8"))
        cfg = yaml.safe_load((d / "config.yaml").read_text(encoding="utf-8"))
        v = val["models"][name]
        lines = [
            f"# {name}",
            "",
            f"Residual {cfg['algo'].upper()} on `{cfg['residual']['base']}` (config "
            f"`{cfg['residual']['base_config']}`) in the bench setting: env `{ENV_ID}` with "
            f"`{cfg['env']['kwargs']}`; `u = clip(u_base + {cfg['residual']['scale']} * a, -1, 1)`, "
            f"`a` decided every {cfg['residual']['policy_period'] * 1e3:g} ms; reward with `tv_weight = "
            f"{cfg['residual']['tv_weight']}` per V/s.",
            "",
            "Trained with:",
            "",
            "    "
            + " ".join(
                ["ehagym train --config", f"configs/rl/bench/{cfg_name}.yaml"]
                + ([f"--set train.seed={cfg['train']['seed']}"] if len(GROUPS[name][1]) == 3 else [])
                + [f"--set train.out={info['run']}"]
            ),
            "",
            f"- decisions: {info['num_timesteps']} ({info['env_steps']} env steps, {info['n_envs']} envs, "
            f"batched VecEnv: {info['batched']}); wall time {info['wall_time_s']:.0f} s "
            f"({info['decisions_per_s']:.0f} decisions/s, {info['decisions_per_cpu_s']:.0f} per CPU s, "
            f"torch threads {info['torch_threads']}, on a shared 2-core machine)",
            f"- committed: {info['committed']} of `{info['run']}`, chosen on "
            f"{info['chosen_on'].split(' (')[0]}",
            "",
            "| candidate | failed | RMS (mm) | TV(u) (V/s) | score (mm) |",
            "|---|---|---|---|---|",
        ]
        for r in v["candidates"]:
            mark = " (chosen)" if r["controller"] == v["chosen"] else ""
            lines.append(
                f"| `{r['controller']}`{mark} | {r['n_failed']} | {r['rmse_mm']:.3f} | {r['tv_V_per_s']:.1f} "
                f"| {r['score_mm']:.3f} |"
            )
        lines += [
            "",
            f"Validation: {len(range(val['seeds'][0], val['seeds'][1] + 1))} seeds; RMS and TV(u) are "
            "means over actuators and the seeds every candidate and the base finish (feasible); score = "
            "RMS + tv_weight x 1 mm x TV(u); fewest failures first, then the lowest score "
            "(`models/benchmark/validation_bench.json`).",
            "",
        ]
        lines += [f"Candidate `runs/bench/{r}`: {RUN_NOTES[r]}." for r in runs if r in RUN_NOTES]
        lines += [""] if any(r in RUN_NOTES for r in runs) else []
        if name == "residual_blf_dsc_sac_bench":
            lines += [
                "Three training seeds (`learning_curve_seeds.png`, `seeds.json`): the committed model is the "
                "best of the six candidates above on the validation seeds.",
                "",
            ]
        mine = [r for r in pb["paired"] if r["candidate"] == f"residual:models/{name}"]
        lines += [
            paired_markdown(
                mine,
                f"## Paired benchmark: {pb['n_episodes']} held-out episodes, seeds "
                f"{pb['seeds'][0]}-{pb['seeds'][1]} (`models/benchmark/paired_bench.json`)",
            ),
            "",
            "![learning curve](learning_curve.png)",
            "",
        ]
        (d / "README.md").write_text("\n".join(lines), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    """Command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("what", choices=["select", "seeds", "grid", "paired", "speed", "readme"])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--decisions", type=int, default=4096, help="speed: decisions per run")
    p.add_argument("--repeats", type=int, default=2, help="speed: batched/dummy pairs")
    p.add_argument(
        "--config", default="residual_blf_dsc_sac", choices=sorted(SPEED), help="speed: training config"
    )
    a = p.parse_args(argv)
    if a.what == "select":
        print(json.dumps(select(a.workers), indent=1, default=float))
    elif a.what == "seeds":
        print(seeds_figure())
    elif a.what == "grid":
        grid(a.workers)
    elif a.what == "paired":
        paired(a.workers)
        print((BENCH_JSON / "paired_bench.md").read_text(encoding="utf-8"))
    elif a.what == "speed":
        print(json.dumps(speed(a.decisions, a.repeats, a.config), indent=1))
    else:
        readmes()
    return 0


if __name__ == "__main__":
    sys.exit(main())
