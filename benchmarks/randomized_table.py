"""Markdown table of the README's randomized benchmark from ``ehagym evaluate`` summary.json files.

Usage: ``python benchmarks/randomized_table.py docs/results/randomized_arm_100/summary.json
[docs/results/randomized_arm_100_paper_bounds/summary.json]``; prints one table per file: episode
counts, failed share of the feasible episodes, the fraction of steps with ``|z1| >= k_c1`` over
``t < 0.5 s`` and ``t >= 0.5 s`` and the RMS error (means over the finished feasible episodes and
both actuators, the harness's ``headline``), and the mean e_max per actuator [95 % CI].
"""

from __future__ import annotations

import json
import sys


def table(path: str) -> str:
    """One markdown table for the summary.json at ``path``."""
    d = json.load(open(path))
    rows = ["| controller | finished feasible / failed / infeasible | failed (share of feasible) | "
            "abs(z1) >= k_c1, 0-0.5 s / t >= 0.5 s (%) | RMS error (mm) | e_max upper arm (mm) "
            "| e_max forearm (mm) |",
            "|---|---|---|---|---|---|---|"]
    for c in d["controllers"]:
        s = d["summaries"][c]
        h = s["headline"]
        cells = []
        for a in s["feasible"]["actuators"]:
            e = a["e_max"]
            cells.append("-" if not e.get("n") else
                         f"{e['mean'] * 1e3:.2f} [{e['ci_low'] * 1e3:.2f}, {e['ci_high'] * 1e3:.2f}]")

        def pct(v):
            return "-" if v is None or v != v else f"{100 * v:.2f}"

        rms = h.get("rmse")
        rows.append(
            f"| `{c}` | {h['n_finished_feasible']} / {s['n_failed']} / {s['n_infeasible']} | "
            f"{h['n_failed_feasible']} of {h['n_feasible']} ({100 * h['failed_feasible_share']:.1f} %) | "
            f"{pct(h.get('z1_violation_fraction_start'))} / {pct(h.get('z1_violation_fraction'))} | "
            f"{'-' if rms is None or rms != rms else f'{rms * 1e3:.3f}'} | {cells[0]} | {cells[1]} |")
    return "\n".join(rows)


if __name__ == "__main__":
    for p in sys.argv[1:]:
        print(f"\n{p}\n\n{table(p)}")
