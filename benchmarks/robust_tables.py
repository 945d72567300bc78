"""Markdown tables of docs/controllers.md "Start-up and saturation" from the judge JSONs.

Usage: ``python benchmarks/robust_tables.py judge`` (fresh seeds 5000-5199, both presets) or
``python benchmarks/robust_tables.py ablation`` (the ``abl_*`` runs on seeds 1000-1049, each a
config over ``blf_dsc`` with ``anti_windup: false``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

RES = Path(__file__).resolve().parent / "results"


def _row(label: str, s: dict) -> str:
    def pair(v, f=100.0, fmt="{:.2f}"):
        return "-" if v is None else " / ".join(fmt.format(x * f) for x in v)

    return (f"| {label} | {s['feasible']} | {s['failed']} ({100 * s['fail_fraction']:.1f} %) | "
            f"{pair(s['rms_mm'], 1.0, '{:.3f}')} | {pair(s['z1_violation'])} | "
            f"{pair(s['z1_violation_start'])} | {s['startup_out_of_bounds']} |")


HEAD = ("| {what} | feasible | failed (share) | RMS error upper / forearm (mm) | abs(z1) >= k_c1, "
        "t >= 0.5 s (%) | same, 0-0.5 s (%) | start-up excursions |\n|---|---|---|---|---|---|---|")


def judge() -> str:
    """Fresh seeds 5000-5199, both presets, every judged controller."""
    out = []
    for preset in ("default", "paper_bounds"):
        out.append(HEAD.format(what=f"`{preset}` ranges, controller"))
        for name in ("blf_dsc", "blf_dsc_plain", "qlf_dob", "pi"):
            p = RES / f"judge_{name}_{preset}_5000.json"
            if p.exists():
                out.append(_row(f"`{name}`", json.loads(p.read_text())["summary"]))
        out.append("")
    return "\n".join(out)


LABELS = {
    "abl_blf_dsc": "`blf_dsc` with `anti_windup: false` (the base of these rows)",
    "abl_no_theta_init": "`theta_init: config`",
    "abl_no_past_feedback": "`past_barrier: floor`",
    "abl_anti_windup": "`anti_windup: true`, `anti_windup_on: all`",
    "abl_rate_bound": "`beta3_bound: rate_closed`",
    "abl_saturation_only": "virtual-control saturation only (`barrier_z3: paper`)",
    "abl_barrier_only": "barrier only (`alpha2_bound: none`)",
    "abl_neither": "neither (`barrier_z3: paper`, `alpha2_bound: none`)",
    "abl_blf_dsc_plain": "`blf_dsc_plain` (all off)",
}


def ablation() -> str:
    """Each switch undone alone on seeds 1000-1049 of the randomized benchmark."""
    out = [HEAD.format(what="undone alone (seeds 1000-1049, `randomize=True`)")]
    for key, label in LABELS.items():
        p = RES / f"judge_{key}_default_1000.json"
        if p.exists():
            out.append(_row(label, json.loads(p.read_text())["summary"]))
    return "\n".join(out)


if __name__ == "__main__":
    for part in sys.argv[1:] or ["judge", "ablation"]:
        print(globals()[part]())
