"""Paper scenario on ``ehagym/HydraulicArm-v0`` (nominal, 3 s, metrics after 0.5 s), and the ablation
of the arm's model mass with the default gains kept (docs/controllers.md).

Every run goes through the one episode loop (:func:`ehagym.evaluation.episode.run_controller`)
and the metrics of :mod:`ehagym.evaluation.metrics`: TV(u) is their total variation of the valve
voltage per second, ``sum |u_k - u_{k-1}| / T`` [V/s]; TV(u), x3bar extremes and the saturation
share are over the whole episode. ``blf_dsc_bench`` runs with ``sensors="encoder8bit"``, every
other row with ideal sensors.

Usage: ``python benchmarks/arm_table.py``; writes ``benchmarks/results/study_arm.json``.
``python benchmarks/arm_table.py eha``: the same columns on ``ehagym/EHA-v0`` (the single EHA,
nominal, paper sine and load); writes ``benchmarks/results/study_eha_tv.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from ehagym.evaluation.cases import ARM_ENV_ID  # noqa: E402
from ehagym.evaluation.episode import run_controller  # noqa: E402
from ehagym.evaluation.metrics import actuator_metrics, bound_excursion, saturation_fraction  # noqa: E402
from ehagym.physics.params import EHAParams  # noqa: E402

#: valve voltage limit of both envs' actuators (Table I) [V]
U_MAX = EHAParams().u_max


def env_kw(name: str) -> dict:
    """Env arguments of the row of ``name`` (``blf_dsc_bench``: the bench's 8-bit encoder)."""
    return {"sensors": "encoder8bit"} if name == "blf_dsc_bench" else {}


def rollout(name: str, config: dict | None, T: float = 2.0, seed: int = 0, env_id: str = ARM_ENV_ID,
            **env_kwargs) -> dict:
    """One episode (default: the nominal arm); metrics per actuator (m, Pa, V/s)."""
    out = run_controller(env_id, name, seed=seed, config=config,
                         env_kwargs={"episode_length": T, **env_kwargs})
    r = out.result
    if r.status != "ok":
        return {"failed": True, "reason": r.termination_reason or r.reason, "steps": r.n_steps}
    win, whole = r.actuators, actuator_metrics(out.trace, transient=0.0)
    return {"failed": False, "e_max": [a.e_max for a in win], "sigma_e": [a.sigma_e for a in win],
            "mu_e": [a.mu_e for a in win], "x3bar_max": [a.x3bar_max for a in whole],
            "x3bar_min": [a.x3bar_min for a in whole],
            "x3bar_over_bar": (bound_excursion(out.trace) * 1e-5).tolist(),
            "e_max_all": [a.e_max for a in whole], "tv_u": [a.u_total_variation for a in whole],
            "u_sat": saturation_fraction(out.trace, [U_MAX] * len(win)).tolist()}


NAMES = ["pi", "pi_tuned", "qlf_dob", "qlf_dob_matched", "blf_dsc", "blf_dsc_paper", "qlf_dob_paper",
         "blf_dsc_bench"]


def _paper_mass(cfg_name: str) -> dict:
    """Override that undoes only the arm model mass (``m_model: null``), every gain kept."""
    import gymnasium as gym

    from agents.base import make_controller

    env = gym.make("ehagym/HydraulicArm-v0")
    acts = make_controller(cfg_name, env, log_signals=False).actuators
    per = [{"m_model": None} for _ in acts]
    if hasattr(acts[0].config, "k_theta"):
        for p, a in zip(per, acts, strict=True):
            p["k_theta"] = list(a.config.k_theta)
    return {"per_actuator": per}


def ablations() -> list[tuple[str, str, dict | None]]:
    """(row label, controller, config) of the ablation rows."""
    return [(f"{n}, m_model = m_1f / m_2f (undone alone, gains kept)", n, _paper_mass(n))
            for n in ("blf_dsc", "qlf_dob")]


def row(label: str, m: dict) -> list[str]:
    """Markdown rows (one per actuator) of one run."""
    if m["failed"]:
        return [f"| {label} | both | failed ({m.get('reason')}, {m.get('steps')} steps) | | | | | | |"]
    return [f"| {label} | {arm} | {m['e_max'][i] * 1e3:.3f} | {m['sigma_e'][i] * 1e3:.3f} | "
            f"{m['mu_e'][i] * 1e3:+.3f} | {m['x3bar_max'][i] * 1e-5:.2f} | {m['x3bar_min'][i] * 1e-5:.2f} | "
            f"{m['tv_u'][i]:.1f} | {m['u_sat'][i]:.3f} |" for i, arm in enumerate(("upper", "fore"))]


HEAD = ["| controller | arm | e_max (mm) | sigma_e (mm) | mu_e (mm) | x3bar max (bar) | x3bar min (bar) "
        "| TV(u) (V/s) | u saturated |", "|---|---|---|---|---|---|---|---|---|"]

def eha_table() -> None:
    """The single-EHA env with the same columns (one actuator)."""
    res = {}
    print("\n".join(HEAD))
    for n in NAMES:
        m = rollout(n, None, T=3.0, env_id="ehagym/EHA-v0", **env_kw(n))
        res[n] = m
        if m["failed"]:
            print(f"| {n} | eha | failed |")
            continue
        print(f"| {n} | eha | {m['e_max'][0] * 1e3:.4f} | {m['sigma_e'][0] * 1e3:.4f} | "
              f"{m['mu_e'][0] * 1e3:+.4f} | {m['x3bar_max'][0] * 1e-5:.2f} | "
              f"{m['x3bar_min'][0] * 1e-5:.2f} | "
              f"{m['tv_u'][0]:.2f} | {m['u_sat'][0]:.3f} |", flush=True)
    (ROOT / "results" / "study_eha_tv.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__" and sys.argv[1:] == ["eha"]:
    eha_table()
elif __name__ == "__main__":
    res = {}
    print("\n".join(HEAD))
    for n in NAMES:
        m = rollout(n, None, T=3.0, **env_kw(n))
        res[n] = m
        print("\n".join(row(n, m)), flush=True)
    print()
    print("\n".join(HEAD))
    for label, n, cfg in ablations():
        m = rollout(n, cfg, T=3.0)
        res[label] = m
        print("\n".join(row(label, m)), flush=True)
    (ROOT / "results" / "study_arm.json").write_text(json.dumps(res, indent=2))
