"""Measurements behind docs/controllers.md: results table, ablations, adaptation, barrier scenario.

Single EHA on the study case of :func:`ehagym.evaluation.cases.eha_case` (``ehagym/EHA-v0``,
RK4 sub-step 2e-5 s, 1 ms control period, input held, ideal sensors, start at rest), paper sine and
load, through the one episode loop (:func:`ehagym.evaluation.episode.run_controller`); metrics of
:mod:`ehagym.evaluation.metrics` over t >= 0.5 s.

Usage: ``python benchmarks/controller_study.py [table|ablation|adaptation|barrier|units ...]``;
writes ``benchmarks/results/study_<part>.json`` and prints markdown tables.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.base import build_controller  # noqa: E402
from ehagym.evaluation.cases import EHA_ENV_ID, eha_case, load_pulse  # noqa: E402
from ehagym.evaluation.episode import run_controller  # noqa: E402
from ehagym.evaluation.metrics import actuator_metrics, bound_excursion, saturation_fraction  # noqa: E402
from ehagym.physics.params import EHAParams  # noqa: E402

NOMINAL = EHAParams()
THETA0 = (2000.0, 2.3e8, 5.2e-3, 1.5e5)
THETA_MIN = (1500.0, 2e8, 5e-3, 1e5)
THETA_MAX = (3000.0, 3e8, 6e-3, 2e5)
BOUNDS = (NOMINAL.x3bar_bounds[0] + 1e5, NOMINAL.x3bar_bounds[1] - 1e5)  # the env's default margin
OUT = ROOT / "benchmarks" / "results"


def evaluate(name, config=None, plant=NOMINAL, T=3.0, k_c1=1e-3, bounds=BOUNDS, load=None, ref=None):
    """Metrics (mm, bar) of one run, and its outcome (trace, controller log).

    ``failed``: the controller or the plant broke, the env ended the episode (end stop,
    cavitation), or the error left +-20 mm. ``load`` and ``ref`` are env load / reference specs.
    """
    ctrl = build_controller(name, [NOMINAL], 1e-3, config=config, k_c1=k_c1, x3bar_bounds=bounds)
    kw = {"params": plant}
    if load is not None:
        kw["load"] = load
    if ref is not None:
        kw["reference"] = ref
    out = run_controller(EHA_ENV_ID, ctrl, env_kwargs=eha_case(T, **kw))
    if out.trace is None or not out.result.actuators:
        return {"failed": True, "reason": out.result.reason}, out
    m, whole = out.result.actuators[0], actuator_metrics(out.trace, transient=0.0)[0]
    res = {
        "e_max": m.e_max * 1e3, "sigma_e": m.sigma_e * 1e3, "mu_e": m.mu_e * 1e3,
        "x3bar_max": m.x3bar_max * 1e-5, "x3bar_min": m.x3bar_min * 1e-5,
        "e_max_all": whole.e_max * 1e3,
        "u_sat": float(saturation_fraction(out.trace, [NOMINAL.u_max])[0]),
        "z1_over_kc1": float(whole.e_max / k_c1),
        "x3bar_over": float(bound_excursion(out.trace, bounds)[0] * 1e-5),
        "x3bar_over_after_0.5s": float(max(m.x3bar_max - bounds[1], bounds[0] - m.x3bar_min, 0.0) * 1e-5),
        "z1_over_kc1_after_0.5s": float(m.e_max / k_c1),
        "failed": bool(out.result.status != "ok" or whole.e_max > 0.02 or not math.isfinite(m.e_max)),
        "reason": out.result.reason,
    }
    return res, out


def fmt(r):
    """One markdown row of metrics."""
    if r.get("failed") and "e_max" not in r:
        return "| diverged | | | | | |"
    return (f"| {r['e_max']:.4f} | {r['sigma_e']:.4f} | {r['mu_e']:+.4f} | {r['x3bar_max']:.2f} | "
            f"{r['x3bar_min']:.2f} | {r['u_sat']:.2f} |")


HEAD = "| e_max (mm) | sigma_e (mm) | mu_e (mm) | x3bar max (bar) | x3bar min (bar) | u saturated |"


def part_table():
    """Paper scenario, nominal and two theta corners, every controller."""
    names = ["pi", "qlf_dob", "qlf_dob_matched", "blf_dsc", "blf_dsc_paper", "qlf_dob_paper"]
    plants = {"nominal": NOMINAL, "theta_min": NOMINAL.with_theta(THETA_MIN),
              "theta_max": NOMINAL.with_theta(THETA_MAX)}
    res = {}
    for pn, plant in plants.items():
        print(f"\n#### plant {pn}\n\n| controller {HEAD}\n|---|---|---|---|---|---|---|")
        for n in names:
            r, _ = evaluate(n, plant=plant)
            res[f"{pn}/{n}"] = r
            print(f"| {n} {fmt(r)}")
    return res


ABLATIONS = {
    "tuned (all deviations)": {},
    "units Pa, m (same numbers)": {"length_unit": "m", "pressure_unit": "Pa"},
    "un-normalized BLFs": {"normalize_barriers": False},
    "constant k_a1, k_b1 of (12); alpha_2 in (p_r, p_s)": {"barrier_z3": "paper", "alpha2_bound": "paper"},
    "alpha_2 not bounded (z3 barrier of (12))": {"barrier_z3": "paper", "alpha2_bound": "none"},
    "sigma terms as printed (regularized)": {"sigma": [1e-3, 1e-2, 1e-2, 5e-3, 1e9]},
    "W1 = 1 (z1 cross term in beta_2)": {"W1": 1.0},
    "W3 = 1 (phi g2 z2 term in beta_3 as printed)": {"W3": 1.0},
    "W4 = W3 (z3 cross term in u as printed)": {"W4": "W3"},
    "tanh k = 1000 1/m (printed)": {"tanh_k": 1000.0},
    "DSC zoh instead of foh": {"dsc_discretization": "zoh"},
    "S_i = beta_i - alpha_i as printed in (17)": {"s_sign_printed": True},
    "tau = 1 ms (printed)": {"tau": [1e-3, 1e-3, 1e-3]},
    "observer starts at d_hat = 0": {"do_init": "zero"},
    "K_d = 100 (printed)": {"K_d": 100.0},
    "k_theta as printed": {"k_theta": [1e3, 3e9, 200.0, 1e6]},
    "adaptation off": {"adapt": False},
    "f32 with (h1 + h2) as printed": {"f32_printed": True},
    "gains k1..k4 as printed": {"k1": 5000.0, "k2": 500.0, "k3": 10.0, "k4": 1.0},
}


def part_ablation():
    """Undo each deviation of blf_dsc_tuned alone."""
    base = build_controller("blf_dsc", [NOMINAL], 1e-3).actuators[0].config
    res = {}
    print(f"\n| undone alone | plant {HEAD}\n|---|---|---|---|---|---|---|---|")
    for label, over in ABLATIONS.items():
        over = dict(over)
        if over.get("W4") == "W3":
            over["W4"] = base.W3
        for pn, plant in (("nominal", NOMINAL), ("theta_max", NOMINAL.with_theta(THETA_MAX))):
            r, _ = evaluate("blf_dsc", config=over, plant=plant)
            res[f"{label}/{pn}"] = r
            print(f"| {label} | {pn} {fmt(r)}")
    return res


def part_units():
    """The tuned law is unit-invariant once its weights are converted.

    Going mm -> m (lengths x a, a = 1e-3) and MPa -> Pa (pressures x p, p = 1e6): the rates
    k1..k4, K_d, W1 and W4 are unchanged; W3 scales by a^2/p^2; every k_theta by a^2 (each law's
    regressor times error scales by a^2 once W3 is converted); the sigma regularizations by (a, a, p).
    """
    base = build_controller("blf_dsc", [NOMINAL], 1e-3).actuators[0].config
    a, p = 1e-3, 1e6
    kt = base.k_theta
    over = {"length_unit": "m", "pressure_unit": "Pa", "W3": base.W3 * a * a / (p * p),
            "k_theta": [k * a * a for k in kt],
            "sigma_eps": [base.sigma_eps[0] * a, base.sigma_eps[1] * a, base.sigma_eps[2] * p]}
    r_mm, _ = evaluate("blf_dsc")
    r_si, _ = evaluate("blf_dsc", config=over)
    r_raw, _ = evaluate("blf_dsc", config={"length_unit": "m", "pressure_unit": "Pa"})
    print(f"| units {HEAD}\n|---|---|---|---|---|---|---|")
    print("| mm, MPa (tuned)", fmt(r_mm))
    print("| m, Pa, weights converted", fmt(r_si))
    print("| m, Pa, same numbers", fmt(r_raw))
    return {"mm_MPa": r_mm, "m_Pa_converted": r_si, "m_Pa_same_numbers": r_raw}


def _ratio(th):
    return np.array([th[2] / th[1], th[3] / th[1]])


def part_adaptation():
    """Eight theta corners, estimates from the paper's initial values (theta_init: config), observer on."""
    lo, hi = np.array(THETA_MIN), np.array(THETA_MAX)
    corners = [tuple(np.where(np.array(b), hi, lo)) for b in
               [(0, 0, 0, 0), (1, 1, 1, 1), (0, 0, 1, 1), (1, 1, 0, 0), (0, 1, 0, 1), (1, 0, 1, 0),
                (0, 1, 1, 0), (1, 0, 0, 1)]]
    res = {}
    print("\n| plant theta / nominal | e_max on / off (mm) | sigma_e on / off (mm) | C_tl err 0 -> 5 s "
          "| K_q err 0 -> 5 s | b err 0 -> 5 s | beta_e err 0 -> 5 s | time on a bound (theta_hat1..4) |")
    print("|---|---|---|---|---|---|---|---|")
    for th_true in corners:
        plant = NOMINAL.with_theta(th_true)
        r_on, o_on = evaluate("blf_dsc", {"theta_init": "config"}, plant=plant, T=5.0)
        r_off, _ = evaluate("blf_dsc", {"adapt": False, "theta_init": "config"}, plant=plant, T=5.0)
        lg = o_on.log
        th = np.stack([lg[f"theta_hat{i}"][:, 0] for i in range(1, 5)], axis=1)
        e0 = _ratio(THETA0) / _ratio(th_true) - 1.0
        e5 = _ratio(th[-1]) / _ratio(th_true) - 1.0
        b0, b5 = THETA0[0] / th_true[0] - 1, th[-1, 0] / th_true[0] - 1
        be0, be5 = THETA0[1] / th_true[1] - 1, th[-1, 1] / th_true[1] - 1
        onb = np.mean((th <= lo * (1 + 1e-9)) | (th >= hi * (1 - 1e-9)), axis=0)
        key = "/".join("max" if a == b else "min" for a, b in zip(th_true, THETA_MAX, strict=True))
        res[key] = {"on": r_on, "off": r_off, "ratio_err0": e0.tolist(), "ratio_err5": e5.tolist(),
                    "b_err": [b0, b5], "beta_err": [be0, be5], "on_bound": onb.tolist()}
        nomr = np.array(th_true) / np.array(NOMINAL.theta)
        print(f"| {key} ({', '.join(f'{x:.2f}' for x in nomr)}) | "
              f"{r_on['e_max']:.4f} / {r_off['e_max']:.3f} | "
              f"{r_on['sigma_e']:.4f} / {r_off['sigma_e']:.3f} | {e0[0]:+.3f} -> {e5[0]:+.3f} | "
              f"{e0[1]:+.3f} -> {e5[1]:+.3f} | {b0:+.3f} -> {b5:+.3f} | {be0:+.3f} -> {be5:+.3f} | "
              f"{', '.join(f'{x:.2f}' for x in onb)} |")
    return res


def part_barrier():
    """Item 6: barrier-active scenarios, qlf_dob_matched vs blf_dsc."""
    res = {}
    lo, hi = NOMINAL.x3bar_bounds
    # A: a margin bound inside Remark 4 (upper load-pressure bound 30 bar) on the paper's scenario
    tight = (lo + 1e5, 30e5)
    # B: a load pulse near the power limit: +250 N for 0.3 s at t = 1.2 s on top of the paper's load
    pulse = load_pulse(250.0, 1.2, 1.5)
    scen = {
        "A: x3bar <= 30 bar (margin bound), paper scenario, k_c1 = 5 mm": {"bounds": tight, "k_c1": 5e-3},
        "A': same, k_c1 = 1 mm": {"bounds": tight},
        "B: +250 N load pulse 1.2-1.5 s, env bounds (Remark 4 - 1 bar), k_c1 = 1 mm": {"load": pulse},
    }
    print("\n| scenario | controller | e_max (mm) | sigma_e (mm) | x3bar max (bar) | x3bar min (bar) "
          "| max x3bar beyond bound, t >= 0.5 s / whole run (bar) | max abs(z1) / k_c1, t >= 0.5 s |")
    print("|---|---|---|---|---|---|---|---|")
    for sn, kw in scen.items():
        for n in ("qlf_dob_matched", "blf_dsc"):
            r, _ = evaluate(n, T=3.0, **kw)
            res[f"{sn}/{n}"] = r
            if "e_max" not in r:
                print(f"| {sn} | {n} | diverged | | | | | |")
                continue
            print(f"| {sn} | {n} | {r['e_max']:.4f} | {r['sigma_e']:.4f} | {r['x3bar_max']:.2f} | "
                  f"{r['x3bar_min']:.2f} | {r['x3bar_over_after_0.5s']:.3f} / {r['x3bar_over']:.3f} | "
                  f"{r['z1_over_kc1_after_0.5s']:.2f} |")
    return res


if __name__ == "__main__":
    parts = sys.argv[1:] or ["table", "ablation", "adaptation", "barrier"]
    OUT.mkdir(parents=True, exist_ok=True)
    for p in parts:
        res = globals()[f"part_{p}"]()
        (OUT / f"study_{p}.json").write_text(json.dumps(res, indent=2, default=float))
