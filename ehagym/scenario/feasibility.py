"""Inverse dynamics of the coupled plant: the load pressure a reference needs, and its margin.

For a cylinder-space reference ``y_d(t)`` (with ``y_d'``, ``y_d''``) the arm's inverse dynamics
give the rod force each actuator must deliver,
``F_i = (M q'' + C q' + g - J^T f_tip)_i / L_i'(q_i)`` (:func:`ehagym.physics.coupled.required_forces`,
which includes the reflected link inertia, the coupling between the joints, gravity, the payload,
the pistons' own mass and the tip load); the hydraulics must add the viscous friction of eq. (4),
so the load pressure is::

    x3bar_i = p_a - v p_b = (F_i + b_i y_i') / A_a

and it must stay inside the Remark-4 bounds ``p_r - v p_s < x3bar < p_s - v p_r``. The
*feasibility margin* of a plant is the smallest distance to either bound over both actuators
and the whole reference [Pa]; a negative margin means no controller can follow the reference
(the chamber pressures would have to leave ``[p_r, p_s]``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehagym.physics.coupled import ArmPlantParams, required_forces

__all__ = [
    "PAPER_AMPLITUDE",
    "PAPER_FREQUENCIES",
    "FeasibilityReport",
    "ReferenceLike",
    "as_reference",
    "feasibility_margin",
    "feasibility_report",
    "load_pressure",
    "paper_reference",
    "report_at",
]

Array = NDArray[np.float64]
Reference = Callable[[Array], tuple[Array, Array, Array]]
#: A reference: ``reference(t) -> (y, y', y'')`` (each ``t.shape + (2,)``), or a pair of objects
#: with ``evaluate(t) -> [y, y', y'', ...]`` of shape ``(k,) + t.shape`` (``ehagym.scenario.references``).
ReferenceLike = Reference | Sequence[Any]
TipLoad = Callable[[Array], Array] | ArrayLike | None

#: Amplitude of the paper's cylinder references ``y_1d``, ``y_2d`` [m] (29 mm).
PAPER_AMPLITUDE = 0.029
#: Frequencies of ``y_1d = 29 sin(1.4 pi t) mm`` and ``y_2d = 29 sin(2 pi t) mm`` [Hz].
PAPER_FREQUENCIES = (0.7, 1.0)
#: Common period of the two references [s] (10/7 s and 1 s repeat together after 10 s).
PAPER_PERIOD = 10.0


def paper_reference(
    t: ArrayLike,
    amplitude: tuple[float, float] | float = PAPER_AMPLITUDE,
    frequency: tuple[float, float] = PAPER_FREQUENCIES,
) -> tuple[Array, Array, Array]:
    """Evaluate the paper's cylinder references around mid-stroke and their derivatives.

    Parameters
    ----------
    t : array_like
        Times [s].
    amplitude : float or (float, float)
        Amplitudes [m] (paper: 29 mm both).
    frequency : (float, float)
        Frequencies [Hz] (paper: 0.7 Hz upper arm, 1 Hz forearm).

    Returns
    -------
    y, yd, ydd : ndarray, shape ``t.shape + (2,)``
        Position [m], velocity [m/s], acceleration [m/s^2].
    """
    t = np.asarray(t, dtype=float)[..., None]
    amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (2,))
    w = 2.0 * np.pi * np.asarray(frequency, dtype=float)
    s, c = np.sin(w * t), np.cos(w * t)
    return amp * s, amp * w * c, -amp * w * w * s


def as_reference(reference: ReferenceLike) -> Reference:
    """Turn a :data:`ReferenceLike` into ``reference(t) -> (y, y', y'')``, each ``t.shape + (2,)``."""
    if callable(reference):
        return reference
    refs = tuple(reference)
    if len(refs) != 2 or not all(hasattr(r, "evaluate") for r in refs):
        raise TypeError("reference must be callable or a pair of objects with evaluate(t)")

    def ref(t: Array) -> tuple[Array, Array, Array]:
        d = [np.asarray(r.evaluate(t), dtype=float) for r in refs]
        return tuple(np.stack([di[k] for di in d], axis=-1) for k in range(3))  # type: ignore[return-value]

    return ref


def _tip(f_tip: TipLoad, t: Array) -> Array:
    if f_tip is None:
        return np.zeros(t.shape + (2,))
    if callable(f_tip):
        return np.asarray(f_tip(t), dtype=float)
    return np.broadcast_to(np.asarray(f_tip, dtype=float), t.shape + (2,))


def load_pressure(
    t: ArrayLike,
    params: ArmPlantParams,
    reference: ReferenceLike = paper_reference,
    f_tip: TipLoad = None,
) -> Array:
    """Load pressure ``x3bar = p_a - v p_b`` [Pa] each actuator needs to follow ``reference``.

    Parameters
    ----------
    t : array_like, shape (T,)
        Times [s].
    params : ArmPlantParams
        The plant (its true parameters).
    reference : callable or pair
        ``reference(t) -> (y, y', y'')``, each ``t.shape + (2,)`` [m, m/s, m/s^2], or a pair of
        ``ehagym.scenario.references`` objects (see :func:`as_reference`).
    f_tip : callable, array_like or None
        Tip force [N] (world frame): ``f_tip(t) -> t.shape + (2,)``, a constant ``(2,)``, or none.

    Returns
    -------
    ndarray, shape ``t.shape + (2,)``
        ``x3bar`` of the upper arm and the forearm [Pa].
    """
    t = np.asarray(t, dtype=float)
    y, yd, ydd = as_reference(reference)(t)
    force = required_forces(y, yd, ydd, params, _tip(f_tip, t))
    out = np.empty(force.shape)
    for i, act in enumerate(params.actuators):
        out[..., i] = (force[..., i] + act.b * yd[..., i]) / act.A_a  # eq. (4): A_a x3bar = F + b y'
    return out


@dataclasses.dataclass(frozen=True)
class FeasibilityReport:
    """Load-pressure demand of a reference on a plant, per actuator (index 0 upper arm).

    Attributes
    ----------
    t : ndarray, shape (T,)
        Times [s].
    x3bar : ndarray, shape (T, 2)
        Required load pressure [Pa].
    lower, upper : ndarray, shape (2,)
        Remark-4 bounds ``p_r - v p_s`` and ``p_s - v p_r`` [Pa].
    """

    t: Array
    x3bar: Array
    lower: Array
    upper: Array

    @property
    def peak(self) -> Array:
        """Largest required ``x3bar`` per actuator [Pa]."""
        return self.x3bar.max(axis=0)

    @property
    def trough(self) -> Array:
        """Smallest required ``x3bar`` per actuator [Pa]."""
        return self.x3bar.min(axis=0)

    @property
    def margins(self) -> Array:
        """Margin to the nearer bound per actuator, ``min(upper - peak, trough - lower)`` [Pa]."""
        return np.minimum(self.upper - self.peak, self.trough - self.lower)

    @property
    def margin_t(self) -> Array:
        """Margin at each time, the smaller over both actuators and both bounds [Pa], shape (T,)."""
        return np.minimum(self.upper - self.x3bar, self.x3bar - self.lower).min(axis=-1)

    @property
    def margin(self) -> float:
        """Feasibility margin of the plant [Pa]: the smaller actuator margin (> 0 feasible)."""
        return float(self.margins.min())

    @property
    def feasible(self) -> bool:
        """``margin > 0``."""
        return self.margin > 0.0

    def table(self) -> str:
        """Markdown table of the figures (bar)."""
        rows = ["| actuator | min x3bar | max x3bar | lower bound | upper bound | margin |",
                "|---|---|---|---|---|---|"]
        for i, name in enumerate(("upper arm", "forearm")):
            vals = (self.trough[i], self.peak[i], self.lower[i], self.upper[i], self.margins[i])
            rows.append(f"| {name} | " + " | ".join(f"{v / 1e5:+.2f} bar" for v in vals) + " |")
        return "\n".join(rows)


def feasibility_report(
    params: ArmPlantParams,
    reference: ReferenceLike = paper_reference,
    f_tip: TipLoad = None,
    t_end: float = PAPER_PERIOD,
    dt: float = 2e-3,
) -> FeasibilityReport:
    """Compute the required load pressures over ``[0, t_end]`` every ``dt`` [s] and the Remark-4 bounds.

    The default horizon is the common period of the paper's two references (10 s), so every
    phase combination of the two joints is covered.
    """
    return report_at(np.arange(0.0, t_end + 0.5 * dt, dt), params, reference, f_tip)


def report_at(
    t: ArrayLike, params: ArmPlantParams, reference: ReferenceLike = paper_reference, f_tip: TipLoad = None
) -> FeasibilityReport:
    """Compute the :class:`FeasibilityReport` at given times ``t`` [s] (for example a control grid)."""
    t = np.asarray(t, dtype=float)
    x3 = load_pressure(t, params, reference, f_tip)
    lower = np.array([a.x3bar_bounds[0] for a in params.actuators])  # Remark 4
    upper = np.array([a.x3bar_bounds[1] for a in params.actuators])
    return FeasibilityReport(t=t, x3bar=x3, lower=lower, upper=upper)


def feasibility_margin(
    params: ArmPlantParams,
    reference: ReferenceLike = paper_reference,
    f_tip: TipLoad = None,
    t_end: float = PAPER_PERIOD,
    dt: float = 2e-3,
) -> float:
    """Scalar feasibility margin [Pa] of a plant for a reference (> 0: physically reachable)."""
    return feasibility_report(params, reference, f_tip, t_end, dt).margin
