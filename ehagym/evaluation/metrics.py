"""Per-episode, per-actuator performance metrics.

Window
------
Every metric is computed over the *evaluation window* ``transient <= t <= t_end`` of an episode,
where ``t = (k + 1) dt`` is the time at the end of control step ``k`` (the instant at which the
``step`` info is sampled). The initial ``transient`` (default :data:`DEFAULT_TRANSIENT` = 0.5 s,
as in the paper's simulations and ``/work/shared/paper/NOTES.md``) is excluded so that the start-up
of a controller from rest (integrators filling, observers converging) does not dominate the
steady tracking indices. ``t_end = None`` means the end of the episode.

The indices of the paper (Sec. IV) are computed on the **true** tracking error ``e = y - y_d``
(``info["e"]``), not on the measured one, so that sensor quantization in the ``encoder8bit``
setting shows up as the tracking degradation it causes and not as measurement noise.

Metrics per actuator (SI units; :data:`METRICS` lists them with units and worst-case direction):

``e_max``        ``max |e|`` [m]
``mu_e``         mean of the signed error ``sum e / n`` [m]
``sigma_e``      sample standard deviation of ``e`` (``n - 1`` in the denominator) [m]
``rmse``         ``sqrt(mean e^2)`` [m]
``x3bar_max``    maximum of the load pressure ``x3bar = p_a - v p_b`` [Pa]
``x3bar_min``    minimum of ``x3bar`` [Pa]
``x3bar_prime_min``  minimum of the paper's ``x3bar' = p_b - p_a / v = -x3bar / v`` [Pa]; so
                 ``x3bar_prime_min = -x3bar_max / v`` exactly, as in Table II
``z1_violation_fraction``     share of window samples with ``|z_1| >= k_c1``
                 (``info["constraints"]["z1"] > 0``)
``x3bar_violation_fraction``  share of window samples with ``x3bar`` outside the configured
                 load-pressure bounds (``constraints["x3bar_upper"] > 0`` or ``["x3bar_lower"] > 0``)
``cavitation_fraction``  share of window samples with a chamber below the env's
                 ``cavitation_pressure`` (``constraints["cavitation"] > 0``; nonzero only when the env
                 does not terminate on cavitation, ``terminate_on``)
``z1_violation_fraction_start``, ``x3bar_violation_fraction_start``, ``cavitation_fraction_start``
                 the same three shares over the start ``0 < t < transient`` (NaN when the transient
                 is 0): how a controller's start-up treats the constraints, apart from its tracking
``u_rms``        control effort, RMS of the applied valve voltage [V]
``u_total_variation``  ``sum |u_k - u_{k-1}|`` over the window, divided by the window length
                 [V/s]: the chatter rate (independent of episode length)
``saturation_share``  share of window samples with the valve command at its limit,
                 ``|u| >= SATURATION_LEVEL u_max`` (:data:`SATURATION_LEVEL` = 0.99; NaN when the
                 trace carries no ``u_max``): how much of the time the law is a relay

Per episode: ``feasibility_margin`` [Pa], the minimum over the whole episode of
``info["feasibility_margin"]``: the smallest distance of the load pressure the reference needs to
the plant's Remark-4 bounds (a property of the drawn plant, load and reference, not of the
controller; negative means no controller can track it within the actuator's limits).

The aggregation of these values over a run's episodes is :mod:`ehagym.evaluation.stats`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_TRANSIENT",
    "METRICS",
    "SATURATION_LEVEL",
    "ActuatorMetrics",
    "EpisodeTrace",
    "MetricSpec",
    "TABLE_METRICS",
    "VIOLATION_METRICS",
    "actuator_metrics",
    "actuator_names",
    "bound_excursion",
    "check_metric_names",
    "saturation_fraction",
    "window_mask",
]

#: Default initial transient excluded from the metrics [s].
DEFAULT_TRANSIENT = 0.5
#: Share of ``u_max`` at which the valve command counts as saturated (``saturation_share``) [-].
SATURATION_LEVEL = 0.99

Worst = Literal["max", "min", "absmax"]


@dataclass(frozen=True, slots=True)
class MetricSpec:
    """Description of one metric.

    Attributes
    ----------
    unit : str
        SI unit of the stored value.
    description : str
        One-line meaning.
    worst : {"max", "min", "absmax"}
        Which direction is worse: largest value, smallest value, or largest magnitude (the worst
        case keeps its sign).
    display_unit : str
        Unit used in tables (mm, bar, ...).
    display_scale : float
        Factor from the SI value to the display unit.
    in_table : bool
        Shown in the default per-actuator table of ``summary.md`` (the violation shares are in
        their own table).
    """

    unit: str
    description: str
    worst: Worst
    display_unit: str
    display_scale: float
    in_table: bool = True


#: Per-actuator metrics (name -> spec), in table order.
METRICS: dict[str, MetricSpec] = {
    "e_max": MetricSpec("m", "maximum absolute tracking error", "max", "mm", 1e3),
    "mu_e": MetricSpec("m", "mean signed tracking error", "absmax", "mm", 1e3),
    "sigma_e": MetricSpec("m", "standard deviation of the tracking error", "max", "mm", 1e3),
    "rmse": MetricSpec("m", "RMS tracking error", "max", "mm", 1e3),
    "x3bar_max": MetricSpec("Pa", "maximum load pressure p_a - v p_b", "max", "bar", 1e-5),
    "x3bar_min": MetricSpec("Pa", "minimum load pressure p_a - v p_b", "min", "bar", 1e-5),
    "x3bar_prime_min": MetricSpec("Pa", "minimum of p_b - p_a / v", "min", "bar", 1e-5),
    "z1_violation_fraction": MetricSpec("-", "share of time with |z_1| >= k_c1", "max", "-", 1.0),
    "x3bar_violation_fraction": MetricSpec(
        "-", "share of time with the load pressure outside its bounds", "max", "-", 1.0
    ),
    "u_rms": MetricSpec("V", "RMS valve voltage (control effort)", "max", "V", 1.0),
    "u_total_variation": MetricSpec("V/s", "total variation of u per second (chatter)", "max", "V/s", 1.0),
    "cavitation_fraction": MetricSpec(
        "-", "share of time with a chamber below the cavitation pressure", "max", "-", 1.0, False
    ),
    "saturation_share": MetricSpec(
        "-", "share of time with the valve command at its limit (|u| >= 0.99 u_max)", "max", "-", 1.0, False
    ),
    "z1_violation_fraction_start": MetricSpec(
        "-", "share of the start (t < transient) with |z_1| >= k_c1", "max", "-", 1.0, False
    ),
    "x3bar_violation_fraction_start": MetricSpec(
        "-", "share of the start with the load pressure outside its bounds", "max", "-", 1.0, False
    ),
    "cavitation_fraction_start": MetricSpec(
        "-", "share of the start with a chamber below the cavitation pressure", "max", "-", 1.0, False
    ),
}
#: The metrics of the default per-actuator table.
TABLE_METRICS: tuple[str, ...] = tuple(n for n, m in METRICS.items() if m.in_table)
#: Violation shares, over the window and over the start: ``(name, window metric, start metric)``.
VIOLATION_METRICS: tuple[tuple[str, str, str], ...] = (
    ("|z1| >= k_c1", "z1_violation_fraction", "z1_violation_fraction_start"),
    ("x3bar outside its bounds", "x3bar_violation_fraction", "x3bar_violation_fraction_start"),
    ("cavitation", "cavitation_fraction", "cavitation_fraction_start"),
)

#: Per-episode metric (not per actuator).
EPISODE_METRICS: dict[str, MetricSpec] = {
    "feasibility_margin": MetricSpec(
        "Pa", "episode feasibility margin (< 0: infeasible for any controller)", "min", "bar", 1e-5
    ),
}


def actuator_names(n_actuators: int) -> list[str]:
    """Names of the actuators in tables and figures (index 0 is the upper arm on the arm).

    Examples
    --------
    >>> actuator_names(1), actuator_names(2)
    (['actuator 0'], ['actuator 0 (upper arm)', 'actuator 1 (forearm)'])
    """
    if n_actuators == 2:
        return ["actuator 0 (upper arm)", "actuator 1 (forearm)"]
    return [f"actuator {i}" for i in range(n_actuators)]


def check_metric_names(names: Sequence[str]) -> list[str]:
    """Validate metric names, raising a :class:`ValueError` that lists the valid ones.

    Parameters
    ----------
    names : sequence of str
        Requested metrics.

    Returns
    -------
    list of str
        The names, in the given order.
    """
    valid = list(METRICS) + list(EPISODE_METRICS)
    bad = [n for n in names if n not in valid]
    if bad:
        raise ValueError(f"unknown metric(s) {bad}; valid metrics are {valid}")
    return list(names)


@dataclass(slots=True)
class EpisodeTrace:
    """Signals recorded from one episode, one row per control step.

    Attributes
    ----------
    dt : float
        Control period [s].
    e : ndarray, shape (n, n_act)
        True tracking error ``y - y_d`` [m].
    x3bar : ndarray, shape (n, n_act)
        Load pressure ``p_a - v p_b`` [Pa].
    u : ndarray, shape (n, n_act)
        Applied valve voltage [V].
    v : ndarray, shape (n_act,)
        Area ratio ``A_b / A_a`` of each actuator [-].
    z1 : ndarray, shape (n, n_act) or None
        Signed position-barrier constraint (``> 0``: violated).
    x3bar_upper, x3bar_lower : ndarray, shape (n, n_act) or None
        Signed load-pressure constraints (``> 0``: violated).
    feasibility_margin : ndarray, shape (n, ...) or None
        Per-step feasibility margin from the env info.
    y, y_d : ndarray, shape (n, n_act) or None
        True position and reference [m] (for plots).
    cavitation : ndarray, shape (n, n_act) or None
        Signed cavitation constraint (``> 0``: a chamber below the cavitation pressure) [Pa].
    u_max : ndarray, shape (n_act,) or None
        Valve voltage limit of each actuator [V] (for ``saturation_share``).
    """

    dt: float
    e: NDArray[np.float64]
    x3bar: NDArray[np.float64]
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    z1: NDArray[np.float64] | None = None
    x3bar_upper: NDArray[np.float64] | None = None
    x3bar_lower: NDArray[np.float64] | None = None
    feasibility_margin: NDArray[np.float64] | None = None
    y: NDArray[np.float64] | None = None
    y_d: NDArray[np.float64] | None = None
    cavitation: NDArray[np.float64] | None = None
    u_max: NDArray[np.float64] | None = None

    @property
    def n_steps(self) -> int:
        """Number of recorded control steps."""
        return int(self.e.shape[0])

    @property
    def t(self) -> NDArray[np.float64]:
        """Time at the end of each step, ``(k + 1) dt`` [s]."""
        return (np.arange(self.n_steps) + 1.0) * self.dt


@dataclass(frozen=True, slots=True, eq=False)
class ActuatorMetrics:
    """Metrics of one actuator over one episode's window (SI units; see :data:`METRICS`).

    NaN marks a metric the episode cannot give (a signal the env does not report, an empty start
    window, or a result file older than the metric); two NaN values compare equal.
    """

    e_max: float
    mu_e: float
    sigma_e: float
    rmse: float
    x3bar_max: float
    x3bar_min: float
    x3bar_prime_min: float
    z1_violation_fraction: float
    x3bar_violation_fraction: float
    u_rms: float
    u_total_variation: float
    cavitation_fraction: float = float("nan")
    z1_violation_fraction_start: float = float("nan")
    x3bar_violation_fraction_start: float = float("nan")
    cavitation_fraction_start: float = float("nan")
    saturation_share: float = float("nan")

    def as_dict(self) -> dict[str, float]:
        """Plain ``{metric: value}`` mapping."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ActuatorMetrics):
            return NotImplemented
        return all(
            a == b or (a != a and b != b)  # NaN == NaN here
            for a, b in zip(self.as_dict().values(), other.as_dict().values(), strict=True)
        )

    def __hash__(self) -> int:
        return hash(tuple(repr(v) for v in self.as_dict().values()))


def window_mask(n_steps: int, dt: float, transient: float, t_end: float | None = None) -> NDArray[np.bool_]:
    """Boolean mask of the steps inside the evaluation window ``transient <= t <= t_end``.

    Parameters
    ----------
    n_steps : int
        Number of control steps.
    dt : float
        Control period [s].
    transient : float
        Initial transient excluded [s].
    t_end : float or None
        End of the window [s]; ``None`` for the end of the episode.

    Raises
    ------
    ValueError
        If fewer than two samples fall inside the window.
    """
    t = (np.arange(n_steps) + 1.0) * dt
    # a boundary on a sample instant is inclusive despite rounding of (k + 1) * dt
    tol = 1e-6 * dt
    mask = t >= transient - tol
    if t_end is not None:
        mask &= t <= t_end + tol
    if int(mask.sum()) < 2:
        raise ValueError(
            f"evaluation window [{transient}, {t_end if t_end is not None else 'end'}] s holds "
            f"{int(mask.sum())} sample(s) of an episode of {n_steps} steps x {dt} s; "
            "shorten the transient or lengthen the episode"
        )
    return mask


def _violation_fraction(*signals: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """Share of samples (per column) where any of the signed constraint signals is > 0."""
    present = [s for s in signals if s is not None]
    if not present:
        return np.full(1, np.nan)
    viol = np.zeros(present[0].shape, dtype=bool)
    for s in present:
        viol |= s > 0.0
    return viol.mean(axis=0)


def actuator_metrics(
    trace: EpisodeTrace, transient: float = DEFAULT_TRANSIENT, t_end: float | None = None
) -> list[ActuatorMetrics]:
    """Compute the per-actuator metrics of one episode over its evaluation window.

    Parameters
    ----------
    trace : EpisodeTrace
        Recorded signals.
    transient : float
        Initial transient excluded [s].
    t_end : float or None
        End of the window [s].

    Returns
    -------
    list of ActuatorMetrics
        One entry per actuator.

    Examples
    --------
    >>> import numpy as np
    >>> e = np.array([[0.0], [1e-3], [-1e-3], [2e-3]])
    >>> tr = EpisodeTrace(dt=0.1, e=e, x3bar=np.zeros((4, 1)), u=np.zeros((4, 1)), v=np.array([0.5]))
    >>> m = actuator_metrics(tr, transient=0.2)[0]
    >>> round(m.e_max, 6), round(m.mu_e, 6)
    (0.002, 0.000667)
    """
    mask = window_mask(trace.n_steps, trace.dt, transient, t_end)
    e = np.asarray(trace.e, dtype=float)[mask]
    x3 = np.asarray(trace.x3bar, dtype=float)[mask]
    u = np.asarray(trace.u, dtype=float)[mask]
    v = np.asarray(trace.v, dtype=float)
    n_act = e.shape[1]

    def _w(a: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
        return None if a is None else np.asarray(a, dtype=float)[mask]

    z1_frac = _violation_fraction(_w(trace.z1))
    x3_frac = _violation_fraction(_w(trace.x3bar_upper), _w(trace.x3bar_lower))
    cav_frac = _violation_fraction(_w(trace.cavitation))
    # the start 0 < t < transient (no samples: NaN)
    start = ((np.arange(trace.n_steps) + 1.0) * trace.dt) < transient - 1e-6 * trace.dt

    def _s(a: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
        return None if a is None else np.asarray(a, dtype=float)[start]

    if start.any():
        z1_s = _violation_fraction(_s(trace.z1))
        x3_s = _violation_fraction(_s(trace.x3bar_upper), _s(trace.x3bar_lower))
        cav_s = _violation_fraction(_s(trace.cavitation))
    else:
        z1_s = x3_s = cav_s = np.full(1, np.nan)

    def _at(frac: NDArray[np.float64], i: int) -> float:
        return float(frac[i] if frac.size == n_act else np.nan)

    duration = e.shape[0] * trace.dt
    if trace.u_max is not None:
        lim = SATURATION_LEVEL * np.asarray(trace.u_max, dtype=float)
        sat = (np.abs(u) >= lim).mean(axis=0)
    else:
        sat = np.full(n_act, np.nan)
    mu = e.mean(axis=0)
    sigma = e.std(axis=0, ddof=1)
    x3_max = x3.max(axis=0)
    out = []
    for i in range(n_act):
        out.append(
            ActuatorMetrics(
                e_max=float(np.abs(e[:, i]).max()),
                mu_e=float(mu[i]),
                sigma_e=float(sigma[i]),
                rmse=float(np.sqrt(np.mean(e[:, i] ** 2))),
                x3bar_max=float(x3_max[i]),
                x3bar_min=float(x3[:, i].min()),
                x3bar_prime_min=float(-x3_max[i] / v[i]),
                z1_violation_fraction=float(z1_frac[i] if z1_frac.size == n_act else np.nan),
                x3bar_violation_fraction=float(x3_frac[i] if x3_frac.size == n_act else np.nan),
                u_rms=float(np.sqrt(np.mean(u[:, i] ** 2))),
                u_total_variation=float(np.abs(np.diff(u[:, i])).sum() / duration),
                cavitation_fraction=_at(cav_frac, i),
                z1_violation_fraction_start=_at(z1_s, i),
                x3bar_violation_fraction_start=_at(x3_s, i),
                cavitation_fraction_start=_at(cav_s, i),
                saturation_share=float(sat[i]),
            )
        )
    return out


def episode_feasibility_margin(trace: EpisodeTrace) -> float | None:
    """Minimum of the per-step feasibility margin over the whole episode (``None`` if not reported)."""
    if trace.feasibility_margin is None:
        return None
    fm = np.asarray(trace.feasibility_margin, dtype=float)
    if fm.size == 0:
        return None
    return float(np.min(fm))


def saturation_fraction(
    trace: EpisodeTrace, u_max: Sequence[float], level: float = 0.999
) -> NDArray[np.float64]:
    """Share of the episode's steps with the valve at its limit, ``|u| >= level u_max``, per actuator.

    Parameters
    ----------
    trace : EpisodeTrace
        Recorded signals (the whole episode counts).
    u_max : sequence of float
        Valve voltage limit of each actuator [V].
    level : float
        Share of ``u_max`` counted as saturated [-].

    Examples
    --------
    >>> tr = EpisodeTrace(dt=0.1, e=np.zeros((4, 1)), x3bar=np.zeros((4, 1)),
    ...                   u=np.array([[0.0], [10.0], [-10.0], [5.0]]), v=np.array([0.5]))
    >>> saturation_fraction(tr, [10.0]).tolist()
    [0.5]
    """
    u = np.abs(np.asarray(trace.u, dtype=float))
    return (u >= level * np.asarray(u_max, dtype=float)).mean(axis=0)


def bound_excursion(trace: EpisodeTrace, bounds: tuple[float, float] | None = None) -> NDArray[np.float64]:
    """Largest excursion of ``x3bar`` past ``bounds = (lo, hi)`` over the episode, per actuator [Pa].

    Zero where the load pressure stayed inside the bounds. ``bounds=None``: the env's bounds, from
    the recorded constraints ``x3bar_upper`` and ``x3bar_lower``.

    Examples
    --------
    >>> tr = EpisodeTrace(dt=0.1, e=np.zeros((3, 1)), x3bar=np.array([[0.0], [3e6], [-1e6]]),
    ...                   u=np.zeros((3, 1)), v=np.array([0.5]))
    >>> bound_excursion(tr, (-2e6, 2.5e6)).tolist()
    [500000.0]
    """
    if bounds is None:
        if trace.x3bar_upper is None or trace.x3bar_lower is None:
            raise ValueError("bound_excursion: the trace holds no x3bar constraints; give the bounds")
        up, low = np.asarray(trace.x3bar_upper, dtype=float), np.asarray(trace.x3bar_lower, dtype=float)
        return np.maximum(np.maximum(up.max(axis=0), low.max(axis=0)), 0.0)
    x3 = np.asarray(trace.x3bar, dtype=float)
    lo, hi = (float(b) for b in bounds)
    return np.maximum(np.maximum(x3.max(axis=0) - hi, lo - x3.min(axis=0)), 0.0)
