"""Gain sensitivity of the model-based controllers: each gain alone halved and doubled.

The paper's experiment in simulation (the ``ehagym reproduce`` scenario: nominal arm, paper sines,
1 kg payload, ideal sensors), through the harness (``ehagym.evaluation.runner.evaluate``, the one
episode loop), for ``qlf_dob`` and ``blf_dsc`` at their configs tuned for the ``ideal`` setting
(``configs/controllers/tuned/ideal/<name>.yaml``, what ``ehagym reproduce`` runs) and with one
gain at 0.5x and 2x: e_max [mm] and TV(u) [V/s] per actuator over t >= 0.5 s. Writes
``benchmarks/results/sensitivity.json``, ``docs/results/sensitivity.md`` and
``docs/img/sensitivity.png`` (atomically).

Usage: ``python benchmarks/sensitivity.py [--length 5.0] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ehagym.configs import ROOT as CONFIG_ROOT  # noqa: E402

import ehagym  # noqa: E402, F401
from ehagym import registry  # noqa: E402
from ehagym.evaluation.reproduce import BASE_ENV_KWARGS, ENV_ID, SEED, TRANSIENT  # noqa: E402
from ehagym.evaluation.runner import atomic_write_text, evaluate  # noqa: E402

GAINS = {"qlf_dob": ("k1", "k2", "k3", "k4", "K_d", "W1", "W3", "W4"),
         "blf_dsc": ("k1", "k2", "k3", "k4", "K_d", "W1", "W3", "W4", "tau")}
FACTORS = (0.5, 2.0)
#: The setting whose tuned configs are perturbed.
SETTING = "ideal"


def tuned_config(name: str) -> tuple[dict, str]:
    """The committed tuned config of ``name`` for :data:`SETTING` (overrides) and its path."""
    import yaml

    rel = f"controllers/tuned/{SETTING}/{name}.yaml"
    cfg = dict(yaml.safe_load(CONFIG_ROOT.joinpath(*rel.split("/")).read_text(encoding="utf-8")) or {})
    cfg.pop("controller", None)
    return cfg, rel


def variants(name: str) -> dict[str, dict]:
    """``{label: config overrides}``: the tuned config and each gain alone at each factor."""
    base, _ = tuned_config(name)
    env = gym.make(ENV_ID)
    cfg = registry.make_controller(name, env, config=base).actuators[0].config
    env.close()
    out: dict[str, dict] = {f"{name}": dict(base)}
    for g in GAINS[name]:
        v = getattr(cfg, g)
        for f in FACTORS:
            new = [float(x) * f for x in v] if isinstance(v, tuple) else float(v) * f
            out[f"{name}:{g}x{f:g}"] = {**base, g: new}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--length", type=float, default=5.0, help="episode length [s]")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    env_kwargs = {**BASE_ENV_KWARGS, "sensors": "ideal", "episode_length": args.length}
    rows = []
    for name in GAINS:
        vs = variants(name)
        res = evaluate({lab: name for lab in vs}, ENV_ID, [SEED], env_kwargs=env_kwargs,
                       controller_configs=vs, transient=TRANSIENT,
                       workers=args.workers)
        for lab in vs:
            ep = res.episode(lab, SEED)
            gain, _, factor = lab.partition(":")[2].partition("x")
            row = {"controller": name, "label": lab, "gain": gain or None,
                   "factor": float(factor) if factor else 1.0, "status": ep.status, "reason": ep.reason}
            for i, arm in enumerate(("upper", "fore")):
                a = ep.actuators[i] if ep.actuators else None
                row[f"e_max_mm_{arm}"] = None if a is None else 1e3 * a.e_max
                row[f"tv_{arm}"] = None if a is None else a.u_total_variation
            rows.append(row)
    doc = {"env_id": ENV_ID, "env_kwargs": env_kwargs, "seed": SEED, "transient": TRANSIENT,
           "configs": {name: tuned_config(name)[1] for name in GAINS}, "rows": rows}
    atomic_write_text(ROOT / "benchmarks" / "results" / "sensitivity.json", json.dumps(doc, indent=1))
    atomic_write_text(ROOT / "docs" / "results" / "sensitivity.md", markdown(rows, args.length))
    figure(rows, ROOT / "docs" / "img" / "sensitivity.png")
    print(markdown(rows, args.length))


def _f(x: float | None) -> str:
    return "fails" if x is None else (f"{x:.3g}" if abs(x) < 100 else f"{x:.0f}")


def markdown(rows: list[dict], length: float) -> str:
    """The table: e_max and TV(u) per actuator for each variant."""
    lines = [f"Nominal arm, paper sines, ideal sensors, {length:g} s, t >= {TRANSIENT} s "
             f"(`python benchmarks/sensitivity.py`), each gain alone scaled from the config tuned for "
             f"`{SETTING}` (`configs/controllers/tuned/{SETTING}/<controller>.yaml`). e_max [mm] and "
             "TV(u) [V/s], upper arm | forearm.", "",
             "| controller | gain | factor | e_max | TV(u) |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| `{r['controller']}` | {r['gain'] or '(tuned)'} | {r['factor']:g} | "
                     f"{_f(r['e_max_mm_upper'])} \\| {_f(r['e_max_mm_fore'])} | "
                     f"{_f(r['tv_upper'])} \\| {_f(r['tv_fore'])} |")
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], path: Path) -> None:
    """e_max of each variant relative to the tuned config, per controller and actuator."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(GAINS), figsize=(11, 3.6), sharey=True)
    for ax, name in zip(np.atleast_1d(axes), GAINS, strict=True):
        mine = [r for r in rows if r["controller"] == name]
        base = next(r for r in mine if r["gain"] is None)
        for j, arm in enumerate(("upper", "fore")):
            for k, f in enumerate(FACTORS):
                ys = []
                for g in GAINS[name]:
                    r = next(x for x in mine if x["gain"] == g and x["factor"] == f)
                    v, b = r[f"e_max_mm_{arm}"], base[f"e_max_mm_{arm}"]
                    ys.append(np.nan if v is None else v / b)
                xs = np.arange(len(GAINS[name])) + (j * 2 + k - 1.5) * 0.18
                ax.bar(xs, ys, width=0.18, label=f"{arm}, x{f:g}")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_yscale("log")
        ax.set_xticks(np.arange(len(GAINS[name])), GAINS[name])
        ax.set_title(f"{name}: e_max / tuned")
    np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


if __name__ == "__main__":
    main()
