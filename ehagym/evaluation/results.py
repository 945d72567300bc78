"""Results of an evaluation: the result type and its writers.

:class:`EvaluationResult` holds every :class:`~ehagym.evaluation.episode.EpisodeResult` of a run and
the per-controller :class:`~ehagym.evaluation.stats.ControllerSummary` (feasible, infeasible and
failed episodes apart, aggregated by :func:`ehagym.evaluation.stats.summarize_controller`), and
writes ``summary.json`` (layout :data:`FORMAT_VERSION`), ``episodes.csv``, ``summary.csv`` and
``summary.md``; :func:`atomic_write_text` is how every result file is written.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ehagym.evaluation.metrics import (
    EPISODE_METRICS,
    METRICS,
    TABLE_METRICS,
    VIOLATION_METRICS,
    EpisodeTrace,
    actuator_names,
    check_metric_names,
)
from ehagym.evaluation.outcome import EpisodeResult
from ehagym.evaluation.stats import ControllerSummary, strict_json

__all__ = [
    "FORMAT_VERSION",
    "EvaluationResult",
    "atomic_write_text",
    "failure_clusters",
]

#: Version of the result files' layout (``summary.json``; version 1 files still load).
FORMAT_VERSION = 2


@dataclass
class EvaluationResult:
    """Everything :func:`evaluate` produced.

    Attributes
    ----------
    env_id : str
        Environment id.
    env_kwargs : dict
        Environment keyword arguments.
    seeds : list of int
        Episode seeds.
    controllers : list of str
        Controller labels, in order.
    n_actuators : int
        Actuators per episode.
    transient, t_end : float, float or None
        Evaluation window [s].
    episodes : list of EpisodeResult
        One per (controller, seed), ordered by controller then seed.
    summaries : dict of str to ControllerSummary
        Per controller.
    n_computed, n_reused : int
        Episodes computed in this call and reused from ``out`` (``resume=True``).
    traces : dict
        ``{(label, seed): (EpisodeTrace, log)}`` when ``record=True``.
    """

    env_id: str
    env_kwargs: dict[str, Any]
    seeds: list[int]
    controllers: list[str]
    n_actuators: int
    transient: float
    t_end: float | None
    episodes: list[EpisodeResult]
    summaries: dict[str, ControllerSummary]
    n_computed: int = 0
    n_reused: int = 0
    controller_configs: dict[str, dict[str, Any]] = field(default_factory=dict)
    traces: dict[tuple[str, int], tuple[EpisodeTrace, dict[str, Any]]] = field(
        default_factory=dict, repr=False, compare=False
    )

    def episode(self, controller: str, seed: int) -> EpisodeResult:
        """Return the result of ``controller`` on ``seed``."""
        for e in self.episodes:
            if e.controller == controller and e.seed == seed:
                return e
        raise KeyError((controller, seed))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping of the whole result (without traces)."""
        return strict_json(
            {
                "format_version": FORMAT_VERSION,
                "env_id": self.env_id,
                "env_kwargs": self.env_kwargs,
                "controller_configs": self.controller_configs,
                "seeds": self.seeds,
                "controllers": self.controllers,
                "n_actuators": self.n_actuators,
                "window": {"transient_s": self.transient, "t_end_s": self.t_end},
                "n_computed": self.n_computed,
                "n_reused": self.n_reused,
                "summaries": {k: s.as_dict() for k, s in self.summaries.items()},
                "episodes": [e.to_dict() for e in self.episodes],
            }
        )

    def episodes_csv(self) -> str:
        """One row per (controller, seed, actuator) with every metric (SI units)."""
        buf = io.StringIO()
        names = list(METRICS)
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["controller", "seed", "actuator", "status", "feasible", "terminated",
                    "feasibility_margin", "n_steps", *names, "reason"])
        for e in self.episodes:
            rows = e.actuators if e.actuators else [None] * self.n_actuators
            for i, a in enumerate(rows):
                vals = [repr(getattr(a, n)) if a is not None else "" for n in names]
                fm = "" if e.feasibility_margin is None else repr(e.feasibility_margin)
                w.writerow([e.controller, e.seed, i, e.status, e.feasible, e.terminated, fm, e.n_steps,
                            *vals, e.reason or ""])
        return buf.getvalue()

    def summary_csv(self) -> str:
        """One row per (controller, group, actuator, metric) with the statistics (SI units)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["controller", "group", "actuator", "metric", "n", "mean", "std", "median", "worst",
                    "ci_low", "ci_high"])
        for label, s in self.summaries.items():
            for gname, g in (("feasible", s.feasible), ("infeasible", s.infeasible)):
                for i, act in enumerate(g.actuators):
                    for m, st in act.items():
                        w.writerow([label, gname, i, m, st.n, st.mean, st.std, st.median, st.worst,
                                    st.ci_low, st.ci_high])
                for m, st in g.episode.items():
                    w.writerow([label, gname, "", m, st.n, st.mean, st.std, st.median, st.worst,
                                st.ci_low, st.ci_high])
        return buf.getvalue()

    def to_markdown(self, metrics: Sequence[str] | None = None) -> str:
        """Markdown summary tables (one per actuator), in display units.

        Each cell is ``mean ± std [95 % CI] (worst)`` over the feasible, successful episodes.
        """
        names = check_metric_names(metrics) if metrics else [*TABLE_METRICS, *EPISODE_METRICS]
        act_names = [n for n in names if n in METRICS]
        lines = [
            f"Evaluation of {', '.join(self.controllers)} on `{self.env_id}`, {len(self.seeds)} seeds, "
            f"window t >= {self.transient} s" + (f", t <= {self.t_end} s" if self.t_end else "") + ".",
            "",
            "Cells: mean ± std [95 % bootstrap CI of the mean] (worst case), over feasible, "
            "successful episodes; infeasible and failed episodes are counted apart.",
            "",
        ]
        show_fm = "feasibility_margin" in names
        head = ["controller", "ok", "failed", "infeasible"] + [
            f"{n} ({METRICS[n].display_unit})" for n in act_names
        ] + (["feasibility_margin (bar)"] if show_fm else [])
        for i in range(self.n_actuators):
            lines.append(f"### {actuator_names(self.n_actuators)[i].capitalize()}")
            lines.append("")
            lines.append("| " + " | ".join(head) + " |")
            lines.append("|" + "---|" * len(head))
            for label in self.controllers:
                s = self.summaries[label]
                failed = f"{s.n_failed} ({s.n_terminated} terminated)" if s.n_terminated else str(s.n_failed)
                cells = [label, str(s.n_ok - s.n_infeasible), failed, str(s.n_infeasible)]
                for n in act_names:
                    st = s.feasible.actuators[i][n] if s.feasible.actuators else None
                    cells.append(_fmt_stat(st, METRICS[n].display_scale))
                if show_fm:
                    spec = EPISODE_METRICS["feasibility_margin"]
                    cells.append(_fmt_stat(s.feasible.episode.get("feasibility_margin"), spec.display_scale))
                lines.append("| " + " | ".join(cells) + " |")
            lines.append("")
        lines += self._robustness_markdown()
        lines += self._failures_markdown()
        return "\n".join(lines)

    def _robustness_markdown(self) -> list[str]:
        tr = self.transient
        lines = [
            "### Robustness",
            "",
            f"Failures among the feasible episodes; violation shares (start t < {tr} s / window "
            f"t >= {tr} s, %) and RMS error, means over the finished feasible episodes and the actuators.",
            "",
            "| controller | feasible | failed (feasible) | failed (infeasible) | "
            + " | ".join(f"{name} (start / window, %)" for name, _, _ in VIOLATION_METRICS)
            + " | RMS error (mm) |",
            "|" + "---|" * (5 + len(VIOLATION_METRICS)),
        ]
        for label in self.controllers:
            h = self.summaries[label].headline
            if not h:
                continue
            share = h["failed_feasible_share"]
            failed = "-"
            if math.isfinite(share):
                failed = f"{h['n_failed_feasible']} ({_fmt_num(100.0 * share)} %)"
            cells = [f"`{label}`", str(h["n_feasible"]), failed, str(h["n_failed_infeasible"])]
            for _, window, start in VIOLATION_METRICS:
                cells.append(f"{_fmt_num(100.0 * h[start])} / {_fmt_num(100.0 * h[window])}")
            cells.append(_fmt_num(1e3 * h["rmse"]))
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        return lines

    def _failures_markdown(self) -> list[str]:
        rows = []
        for lab, s in self.summaries.items():
            analyses = s.failure_analyses or tuple((sd, None, None) for sd, _ in s.failures)
            for (seed, msg), (_, feas, fa) in zip(s.failures, analyses, strict=True):
                rows.append((lab, seed, feas, fa, msg))
        if not rows:
            return []
        lines = [
            "### Failed episodes",
            "",
            "Actuator 0 is the single EHA or the upper arm, 1 the forearm. First saturation: the earliest "
            "of the valve command at +-u_max, the load pressure at its bounds (x3bar_upper / x3bar_lower), "
            "a chamber at the supply or the return pressure; then the first instant of every other "
            "kind (`ehagym.evaluation.failures`).",
            "",
            "| controller | seed | feasible | reason | actuator | t (s) | first saturation | at (s) | "
            "saturations, first instant (s) | message |",
            "|" + "---|" * 10,
        ]
        for lab, seed, feas, fa, msg in rows:
            if fa is None:
                lines.append(f"| `{lab}` | {seed} | {_yes(feas)} | - | - | - | - | - | - | {msg} |")
                continue
            first = fa.first_saturation
            sats = ", ".join(f"{x.kind}({x.actuator}) {x.t:.3f}" for x in fa.saturations) or "none"
            lines.append(
                f"| `{lab}` | {seed} | {_yes(feas)} | {fa.reason} | "
                f"{'-' if fa.actuator is None else fa.actuator} | {fa.t:.3f} | "
                f"{'none' if first is None else f'{first.kind} ({first.actuator})'} | "
                f"{'-' if first is None else f'{first.t:.3f}'} | {sats} | {msg} |"
            )
        lines.append("")
        clusters = failure_clusters(self.episodes, self.transient)
        if clusters:
            lines += [
                "### Failure clusters",
                "",
                "Failed episodes grouped by reason, failing actuator, time (before / after "
                f"{self.transient} s) and first saturation, counted per controller.",
                "",
                "| reason | actuator | when | first saturation | "
                + " | ".join(f"`{c}`" for c in self.controllers) + " | total |",
                "|" + "---|" * (5 + len(self.controllers)),
            ]
            for c in clusters:
                counts = [str(c["counts"].get(lab, 0)) for lab in self.controllers]
                lines.append(f"| {c['reason']} | {c['actuator']} | {c['when']} | {c['first_saturation']} | "
                             + " | ".join(counts) + f" | {c['total']} |")
            lines.append("")
        return lines

    def save(self, out: str | os.PathLike[str], metrics: Sequence[str] | None = None) -> dict[str, Path]:
        """Write ``summary.json``, ``episodes.csv``, ``summary.csv`` and ``summary.md`` to ``out``.

        Returns
        -------
        dict of str to Path
            The files written.
        """
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        files = {
            "json": out / "summary.json",
            "episodes_csv": out / "episodes.csv",
            "summary_csv": out / "summary.csv",
            "markdown": out / "summary.md",
        }
        atomic_write_text(files["json"], json.dumps(self.to_dict(), indent=1, allow_nan=False))
        atomic_write_text(files["episodes_csv"], self.episodes_csv())
        atomic_write_text(files["summary_csv"], self.summary_csv())
        atomic_write_text(files["markdown"], self.to_markdown(metrics))
        return files


def _yes(flag: bool | None) -> str:
    return "-" if flag is None else ("yes" if flag else "no")


def failure_clusters(episodes: Sequence[EpisodeResult], transient: float) -> list[dict[str, Any]]:
    """Group failed episodes by reason, failing actuator, before/after ``transient`` and first saturation.

    Returns
    -------
    list of dict
        ``{"reason", "actuator", "when", "first_saturation", "counts": {controller: n}, "total",
        "seeds": {controller: [seed, ...]}}``, largest clusters first. ``when`` is ``"t < T"`` or
        ``"t >= T"``; an episode without an analysis (older result files) is grouped by its
        ``termination_reason`` alone.
    """
    groups: dict[tuple[str, str, str, str], dict[str, Any]] = {}
    for e in episodes:
        if e.status == "ok":
            continue
        fa = e.failure
        if fa is None:
            key = (e.termination_reason or "unknown", "-", "-", "-")
        else:
            when = f"t < {transient:g} s" if fa.t < transient else f"t >= {transient:g} s"
            act = "-" if fa.actuator is None else str(fa.actuator)
            first = "none" if fa.first_saturation is None else (
                f"{fa.first_saturation.kind} ({fa.first_saturation.actuator})")
            key = (fa.reason, act, when, first)
        g = groups.setdefault(key, {"reason": key[0], "actuator": key[1], "when": key[2],
                                    "first_saturation": key[3], "counts": {}, "seeds": {}, "total": 0})
        g["counts"][e.controller] = g["counts"].get(e.controller, 0) + 1
        g["seeds"].setdefault(e.controller, []).append(e.seed)
        g["total"] += 1
    return sorted(groups.values(), key=lambda g: (-g["total"], g["reason"], g["actuator"], g["when"],
                                                  g["first_saturation"]))


def _fmt_stat(st: Any, scale: float) -> str:
    if st is None or st.n == 0:
        return "-"
    f = _fmt_num
    return (f"{f(st.mean * scale)} ± {f(st.std * scale)} [{f(st.ci_low * scale)}, {f(st.ci_high * scale)}] "
            f"({f(st.worst * scale)})")


def _fmt_num(x: float) -> str:
    if not math.isfinite(x):
        return "nan"
    if x != 0 and (abs(x) < 1e-2 or abs(x) >= 1e4):
        return f"{x:.2e}"
    return f"{x:.3f}"


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically: a temporary file in the same folder, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
