"""Measurements behind docs/controllers.md "Randomized plants": failure mechanism, ablations.

Usage: ``python benchmarks/robust_study.py [figure|seeds|barrier|qlf ...]``; writes
``benchmarks/results/robust_<part>.json`` (atomically) and prints markdown tables.

``blf_dsc`` runs here with ``anti_windup: false`` (the base of the ablations; the anti-windup has
its own row and its own test), except in ``seeds``, which runs the default law.

* ``figure``: seed 1092 of the committed randomized benchmark (``ehagym/HydraulicArm-v0``,
  ``randomize=True``, 3 s), upper arm, ``blf_dsc_plain`` against ``blf_dsc`` over the first 0.3 s:
  ``docs/img/robust_startup_1092.png``.
* ``seeds``: the ten seeds BLF-DSC lost in that benchmark, every controller (and the ideal-setting
  tuning results, ``config:controllers/tuned/ideal/<name>.yaml``), 3 s.
* ``barrier``: the barrier-active single-EHA scenarios of ``controller_study.py barrier`` with each
  start-up / saturation switch of BLF-DSC undone alone, and barrier / virtual-control saturation
  on and off.
* ``qlf``: each deviation of the tuned QLF-DOB undone alone (paper scenario, nominal and theta_max).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from controller_study import NOMINAL, THETA_MAX, evaluate  # noqa: E402

from ehagym.evaluation.cases import ARM_ENV_ID, load_pulse  # noqa: E402
from ehagym.evaluation.episode import EpisodeOutcome, run_controller  # noqa: E402
from ehagym.evaluation.metrics import actuator_metrics  # noqa: E402

#: the randomized arm of the committed benchmark
ARM_KWARGS = {"randomize": True, "episode_length": 3.0}

OUT = ROOT / "benchmarks" / "results"
TEN = (1007, 1012, 1034, 1043, 1063, 1065, 1071, 1082, 1088, 1092)

#: each start-up / saturation switch of blf_dsc undone alone, and the barrier / saturation grid;
#: the base is blf_dsc with ``anti_windup: false`` (its row measures the anti-windup)
_BASE = {"anti_windup": False}
BLF_ROWS = {
    "blf_dsc (both: moving z3 barrier and alpha_2 saturation)": {},
    "virtual-control saturation only (constant barrier of (12))": {"barrier_z3": "paper"},
    "barrier only (alpha_2 unbounded)": {"alpha2_bound": "none"},
    "neither": {"barrier_z3": "paper", "alpha2_bound": "none"},
    "theta_init: config (estimates from theta0)": {"theta_init": "config"},
    "past_barrier: floor (k3 feedback at the floor past the barrier)": {"past_barrier": "floor"},
    "anti_windup on": {"anti_windup": True, "anti_windup_on": "all"},
    "spool rate bound on (rate_closed, 2 %)": {"beta3_bound": "rate_closed", "beta3_margin": 0.02},
    "g3 floor 1 bar (the arm's sqrt_floor)": {"sqrt_floor": 1e5},
    "k1 feedback past the z1 barrier (past_barrier_z1: feedback)": {"past_barrier_z1": "feedback"},
}
BLF_ROWS = {k: {**_BASE, **v} for k, v in BLF_ROWS.items()}


def _write(part: str, res: dict) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"robust_{part}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(res, indent=1, default=float))
    os.replace(tmp, path)


def _arm_run(name: str, seed: int, T: float, config: dict | None = None) -> tuple[EpisodeOutcome, tuple]:
    """The first ``T`` s of the randomized arm's episode ``seed``; the outcome and ``(t_end, reason)``.

    ``reason`` is the env's termination reason, the failure reason of a broken run, or ``None``;
    metrics over ``t >= 0.5 s``.
    """
    if name == "blf_dsc" and config is None:
        config = dict(_BASE)
    out = run_controller(ARM_ENV_ID, name, seed=seed, config=config, env_kwargs=ARM_KWARGS,
                         max_steps=int(round(T / 1e-3)))
    r = out.result
    reason = r.termination_reason if r.terminated else (r.reason if out.trace is None else None)
    return out, (r.n_steps * 1e-3, reason)


def _episode_plant(seed: int) -> dict:
    """The true plant drawn for ``seed`` (``info["episode"]["plant"]`` of the reset)."""
    import gymnasium as gym

    env = gym.make(ARM_ENV_ID, **ARM_KWARGS)
    _, info = env.reset(seed=seed)
    bounds = env.unwrapped.x3bar_bounds
    env.close()
    return {"plant": info["episode"]["plant"], "x3bar_bounds": bounds}


def part_figure() -> dict:
    """Seed 1092, upper arm: x3bar, valve command, error and theta_hat_4, plain vs fixed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = {}
    fig, ax = plt.subplots(4, 1, figsize=(7.5, 8.5), sharex=True)
    for name, style in (("blf_dsc_plain", "C3"), ("blf_dsc", "C0")):
        out, end = _arm_run(name, 1092, 0.3)
        tr, lg = out.trace, out.log
        t = tr.t
        x3 = tr.x3bar[:, 0] / 1e5
        ax[0].plot(t, x3, style, label=name)
        ax[1].plot(t, tr.u[:, 0], style)
        ax[2].plot(t, np.abs(tr.e[:, 0]) * 1e3, style)
        ax[3].plot(t, lg["theta_hat4"][: len(t), 0] / 1e5, style)
        res[name] = {"end": end, "u_first_8": [float(u) for u in tr.u[:8, 0]],
                     "x3bar_max_bar": float(x3.max()),
                     "e_max_mm": float(actuator_metrics(tr, transient=0.0)[0].e_max * 1e3),
                     "theta_hat4_0": float(lg["theta_hat4"][0, 0])}
    drawn = _episode_plant(1092)
    hi = drawn["x3bar_bounds"][1]
    true_th4 = drawn["plant"]["upper"]["beta_e_K_q"]
    res["true_theta4_upper"] = true_th4
    ax[0].axhline(hi / 1e5, color="k", ls="--", lw=0.8, label="x3bar bounds")
    ax[0].set_ylabel("x3bar upper arm (bar)")
    ax[0].legend(loc="lower right", fontsize=8)
    ax[1].set_ylabel("u (V)")
    ax[2].set_ylabel("|e| (mm)")
    ax[2].set_yscale("log")
    ax[2].axhline(1.0, color="k", ls=":", lw=0.8)
    ax[3].set_ylabel("theta_hat_4 (1e5)")
    ax[3].axhline(true_th4 / 1e5, color="k", ls=":", lw=0.8)
    ax[3].set_xlabel("t (s)")
    fig.suptitle("seed 1092, randomized arm: start-up kick (plain) and the fixed law")
    fig.tight_layout()
    img = ROOT / "docs" / "img" / "robust_startup_1092.png"
    fig.savefig(img, dpi=110)
    print(json.dumps(res, indent=1))
    return res


def part_seeds() -> dict:
    """The ten seeds, every controller, 3 s: how each episode ends and its worst error."""
    res = {}
    names = ("pi", "qlf_dob_plain", "qlf_dob", "qlf_dob_matched", "blf_dsc_plain", "blf_dsc",
             "config:controllers/tuned/ideal/qlf_dob.yaml", "config:controllers/tuned/ideal/blf_dsc.yaml")
    print("| seed | " + " | ".join(names) + " |\n|---|" + "---|" * len(names))
    for s in TEN:
        cells = []
        for n in names:
            out, end = _arm_run(n, s, 3.0, config={} if n == "blf_dsc" else None)
            acts = out.result.actuators
            emax = max(a.e_max for a in acts) * 1e3 if acts else float("nan")
            res[f"{s}/{n}"] = {"end": end, "e_max_window_mm": emax}
            cells.append(f"{end[1]} at {end[0]:.3f} s" if end and end[1] else f"{emax:.3f} mm")
        print(f"| {s} | " + " | ".join(cells) + " |")
    return res


def part_barrier() -> dict:
    """Barrier-active scenarios (controller_study.py barrier) with each switch undone alone."""
    lo, _ = NOMINAL.x3bar_bounds
    tight = (lo + 1e5, 30e5)

    pulse = load_pulse(250.0, 1.2, 1.5)
    scen = {"A (x3bar <= 30 bar, k_c1 = 5 mm)": {"bounds": tight, "k_c1": 5e-3},
            "A' (same, k_c1 = 1 mm)": {"bounds": tight},
            "B (+250 N pulse, env bounds, k_c1 = 1 mm)": {"load": pulse}}
    rows = [("qlf_dob_matched", "qlf_dob_matched", {}), ("blf_dsc_plain", "blf_dsc_plain", {})]
    rows += [(label, "blf_dsc", over) for label, over in BLF_ROWS.items()]
    res = {}
    print("| scenario | law | e_max (mm) | sigma_e (mm) | x3bar max / min (bar) | x3bar beyond "
          "bound, t >= 0.5 s / whole run (bar) | max abs(z1)/k_c1, t >= 0.5 s |\n"
          "|---|---|---|---|---|---|---|")
    for sn, kw in scen.items():
        for label, name, over in rows:
            r, _ = evaluate(name, config=over or None, T=3.0, **kw)
            res[f"{sn}/{label}"] = r
            if "e_max" not in r:
                print(f"| {sn} | {label} | diverged | | | | |")
                continue
            print(f"| {sn} | {label} | {r['e_max']:.4f} | {r['sigma_e']:.4f} | {r['x3bar_max']:.2f} / "
                  f"{r['x3bar_min']:.2f} | {r['x3bar_over_after_0.5s']:.3f} / {r['x3bar_over']:.3f} | "
                  f"{r['z1_over_kc1_after_0.5s']:.2f} |")
    return res


def part_qlf() -> dict:
    """Each deviation of the tuned QLF-DOB undone alone, paper scenario."""
    from agents.base import build_controller

    base = build_controller("qlf_dob", [NOMINAL], 1e-3).actuators[0].config
    over_rows = {
        "qlf_dob (tuned, all deviations)": {},
        "weights W1 = W3 = W4 = 1 (printed)": {"W1": 1.0, "W3": 1.0, "W4": 1.0},
        "W4 = W3 (z3 cross term in u at full weight)": {"W4": base.W3},
        "tanh k = 1000 1/m (printed)": {"tanh_k": 1000.0},
        "gains k1..k4 = 5000, 500, 10, 1 (printed)": {"k1": 5000.0, "k2": 500.0, "k3": 10.0, "k4": 1.0},
        "theta_init: config": {"theta_init": "config"},
        "anti_windup off": {"anti_windup": False},
        "g3 floor 1 bar (the arm's sqrt_floor)": {"sqrt_floor": 1e5},
    }
    res = {}
    print("| undone alone | plant | e_max (mm) | sigma_e (mm) | mu_e (mm) | x3bar max (bar) "
          "| x3bar min (bar) | u saturated |\n|---|---|---|---|---|---|---|---|")
    for label, over in over_rows.items():
        for pn, plant in (("nominal", NOMINAL), ("theta_max", NOMINAL.with_theta(THETA_MAX))):
            r, _ = evaluate("qlf_dob", config=over or None, plant=plant)
            res[f"{label}/{pn}"] = r
            if "e_max" not in r:
                print(f"| {label} | {pn} | diverged | | | | | |")
                continue
            print(f"| {label} | {pn} | {r['e_max']:.4f} | {r['sigma_e']:.4f} | {r['mu_e']:+.4f} | "
                  f"{r['x3bar_max']:.2f} | {r['x3bar_min']:.2f} | {r['u_sat']:.2f} |")
    return res


if __name__ == "__main__":
    for p in sys.argv[1:] or ["figure", "seeds", "barrier", "qlf"]:
        _write(p, globals()[f"part_{p}"]())
