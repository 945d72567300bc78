"""Why an episode failed: when, on which actuator, and what saturated first before it.

:func:`analyze_failure` reads the recorded signals of a failed episode (:class:`FailureTrace`, one
row per control step, ``t = (k + 1) dt``) and returns a :class:`FailureAnalysis`:

* ``reason``: ``end_stop``, ``cavitation``, ``non_finite`` (the plant state or a plant signal),
  ``non_finite_action``, ``controller_error`` (the controller raised or could not be built) or
  ``no_metrics`` (the episode ran but its metric window is empty or not finite);
* ``t``: time of the failure [s] (the last recorded step);
* ``actuator``: the actuator that failed (the deepest end-stop penetration or the lowest chamber
  pressure at the last step; ``None`` when the failure is not one actuator's);
* ``saturations``: the first instant of each saturation kind on each actuator up to the failure,
  and ``first_saturation``, the earliest of them (ties: :data:`SATURATION_KINDS` order, then the
  lower actuator index).

Saturation kinds (:data:`SATURATION_KINDS`), per actuator:

``valve``        applied command at its limit, ``|u| >= (1 - 1e-6) u_max`` [V]
``x3bar_upper``  load pressure ``x3bar = p_a - v p_b`` at or above the env's upper bound
                 (``info["constraints"]["x3bar_upper"] >= 0``; Remark 4's bound less ``x3bar_margin``)
``x3bar_lower``  load pressure at or below the lower bound (``constraints["x3bar_lower"] >= 0``)
``supply``       a chamber pressure at the supply, ``max(p_a, p_b) >= p_s - tol``
``return``       a chamber pressure at the return, ``min(p_a, p_b) <= p_r + tol``

with ``tol = chamber_tolerance (p_s - p_r)`` (default 1 %, 0.38 bar at Table I's pressures: well
clear of the chambers in nominal tracking, which stay 0.7 bar or more from both rails) and the
episode's true supply ``p_s`` (drawn on the arm) and return ``p_r``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CHAMBER_TOLERANCE",
    "FAILURE_REASONS",
    "SATURATION_KINDS",
    "FailureAnalysis",
    "FailureTrace",
    "Saturation",
    "analyze_failure",
    "failure_reason",
]

Array = NDArray[np.float64]

#: Saturation kinds, in tie-break order.
SATURATION_KINDS = ("valve", "x3bar_upper", "x3bar_lower", "supply", "return")
#: Failure reasons reported by :func:`analyze_failure`.
FAILURE_REASONS = (
    "end_stop",
    "cavitation",
    "non_finite",
    "non_finite_action",
    "controller_error",
    "no_metrics",
)
#: Default chamber-pressure tolerance of ``supply`` / ``return``, a share of ``p_s - p_r`` [-].
CHAMBER_TOLERANCE = 0.01
#: Relative tolerance of the valve-limit test [-].
VALVE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Saturation:
    """First instant of one saturation kind on one actuator.

    Attributes
    ----------
    kind : str
        One of :data:`SATURATION_KINDS`.
    actuator : int
        Actuator index (0: the single EHA or the upper arm, 1: the forearm).
    t : float
        Time of the first saturated sample [s].
    """

    kind: str
    actuator: int
    t: float

    def as_dict(self) -> dict[str, Any]:
        """Plain mapping."""
        return {"kind": self.kind, "actuator": self.actuator, "t": self.t}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Saturation:
        """Inverse of :meth:`as_dict`."""
        return cls(str(d["kind"]), int(d["actuator"]), float(d["t"]))


@dataclass(frozen=True)
class FailureAnalysis:
    """When, where and after which saturation an episode failed (see the module docstring).

    Attributes
    ----------
    reason : str
        One of :data:`FAILURE_REASONS`.
    t : float
        Time of the failure [s] (0 when nothing ran).
    actuator : int or None
        The failing actuator, ``None`` if not one actuator's failure.
    first_saturation : Saturation or None
        The earliest saturation up to the failure.
    saturations : tuple of Saturation
        The first instant of every kind on every actuator that saturated, in time order.
    """

    reason: str
    t: float
    actuator: int | None
    first_saturation: Saturation | None = None
    saturations: tuple[Saturation, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready mapping."""
        return {
            "reason": self.reason,
            "t": self.t,
            "actuator": self.actuator,
            "first_saturation": None if self.first_saturation is None else self.first_saturation.as_dict(),
            "saturations": [s.as_dict() for s in self.saturations],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FailureAnalysis:
        """Inverse of :meth:`as_dict`."""
        fs = d.get("first_saturation")
        return cls(
            reason=str(d["reason"]),
            t=float(d["t"]),
            actuator=None if d.get("actuator") is None else int(d["actuator"]),
            first_saturation=None if fs is None else Saturation.from_dict(fs),
            saturations=tuple(Saturation.from_dict(s) for s in d.get("saturations", ())),
        )

    def describe(self) -> str:
        """One line: ``end_stop on actuator 0 at 0.261 s; first saturation valve (0) at 0.004 s``."""
        where = "" if self.actuator is None else f" on actuator {self.actuator}"
        first = self.first_saturation
        sat = ("no saturation before" if first is None
               else f"first saturation {first.kind} ({first.actuator}) at {first.t:.3f} s")
        return f"{self.reason}{where} at {self.t:.3f} s; {sat}"


@dataclass
class FailureTrace:
    """The signals :func:`analyze_failure` reads, one row per recorded step (any may be ``None``).

    Attributes
    ----------
    dt : float
        Control period [s].
    u : ndarray, shape (n, n_act)
        Applied valve voltage [V].
    x3bar_upper, x3bar_lower : ndarray, shape (n, n_act)
        Signed load-pressure constraints (``>= 0``: at or beyond the bound) [Pa].
    p_a, p_b : ndarray, shape (n, n_act)
        True chamber pressures, gauge [Pa].
    cavitation : ndarray, shape (n, n_act)
        Signed cavitation constraint ``cavitation_pressure - min(p_a, p_b)`` [Pa].
    end_stop : ndarray, shape (n, n_act)
        Signed end-stop constraint ``|y| - stroke / 2`` [m].
    """

    dt: float
    u: Array | None = None
    x3bar_upper: Array | None = None
    x3bar_lower: Array | None = None
    p_a: Array | None = None
    p_b: Array | None = None
    cavitation: Array | None = None
    end_stop: Array | None = None

    @property
    def n_steps(self) -> int:
        """Recorded steps."""
        for a in (self.u, self.x3bar_upper, self.p_a, self.end_stop):
            if a is not None:
                return int(np.asarray(a).shape[0])
        return 0


def failure_reason(message: str | None, termination_reason: str | None) -> str:
    """Classify a failed episode from the harness's message and the env's termination reason."""
    if termination_reason in ("end_stop", "cavitation", "non_finite"):
        return str(termination_reason)
    msg = message or ""
    if "non-finite action" in msg:
        return "non_finite_action"
    if msg.startswith("controller"):
        return "controller_error"
    if "non-finite" in msg:
        return "non_finite"
    return "no_metrics"


def _first_true(mask: NDArray[np.bool_]) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def _failing_actuator(reason: str, tr: FailureTrace) -> int | None:
    if reason == "end_stop" and tr.end_stop is not None and len(tr.end_stop):
        return int(np.argmax(np.asarray(tr.end_stop)[-1]))
    if reason == "cavitation" and tr.cavitation is not None and len(tr.cavitation):
        return int(np.argmax(np.asarray(tr.cavitation)[-1]))
    return None


def analyze_failure(
    trace: FailureTrace,
    reason: str,
    *,
    u_max: Array,
    p_s: float | None,
    p_r: Array | None,
    chamber_tolerance: float = CHAMBER_TOLERANCE,
) -> FailureAnalysis:
    """Analyse a failed episode (see the module docstring).

    Parameters
    ----------
    trace : FailureTrace
        Signals up to the failure.
    reason : str
        One of :data:`FAILURE_REASONS` (:func:`failure_reason`).
    u_max : ndarray, shape (n_act,)
        Valve voltage limit per actuator [V].
    p_s : float or None
        The episode's true supply pressure, gauge [Pa] (``None``: skip ``supply``).
    p_r : ndarray, shape (n_act,) or None
        Return pressure per actuator, gauge [Pa] (``None``: skip ``return``).
    chamber_tolerance : float
        Tolerance of ``supply`` / ``return`` as a share of ``p_s - p_r`` [-].

    Returns
    -------
    FailureAnalysis
    """
    if reason not in FAILURE_REASONS:
        raise ValueError(f"reason must be one of {FAILURE_REASONS}, got {reason!r}")
    if not (math.isfinite(chamber_tolerance) and 0.0 <= chamber_tolerance < 0.5):
        raise ValueError(f"chamber_tolerance must be in [0, 0.5), got {chamber_tolerance!r}")
    n = trace.n_steps
    t_fail = n * trace.dt
    u_max = np.asarray(u_max, dtype=float)
    masks: dict[str, NDArray[np.bool_] | None] = dict.fromkeys(SATURATION_KINDS)
    with np.errstate(invalid="ignore"):
        if trace.u is not None:
            masks["valve"] = np.abs(np.asarray(trace.u, dtype=float)) >= (1.0 - VALVE_TOLERANCE) * u_max
        if trace.x3bar_upper is not None:
            masks["x3bar_upper"] = np.asarray(trace.x3bar_upper, dtype=float) >= 0.0
        if trace.x3bar_lower is not None:
            masks["x3bar_lower"] = np.asarray(trace.x3bar_lower, dtype=float) >= 0.0
        if trace.p_a is not None and trace.p_b is not None and p_s is not None and p_r is not None:
            pa = np.asarray(trace.p_a, dtype=float)
            pb = np.asarray(trace.p_b, dtype=float)
            p_r = np.asarray(p_r, dtype=float)
            tol = chamber_tolerance * (float(p_s) - p_r)
            masks["supply"] = np.maximum(pa, pb) >= float(p_s) - tol
            masks["return"] = np.minimum(pa, pb) <= p_r + tol
    sats: list[tuple[int, int, int, Saturation]] = []
    for ki, kind in enumerate(SATURATION_KINDS):
        m = masks[kind]
        if m is None or m.size == 0:
            continue
        for j in range(m.shape[1]):
            k = _first_true(m[:, j])
            if k is not None:
                sats.append((k, ki, j, Saturation(kind, j, (k + 1) * trace.dt)))
    sats.sort(key=lambda s: s[:3])
    ordered = tuple(s[3] for s in sats)
    return FailureAnalysis(
        reason=reason,
        t=t_fail,
        actuator=_failing_actuator(reason, trace),
        first_saturation=ordered[0] if ordered else None,
        saturations=ordered,
    )
