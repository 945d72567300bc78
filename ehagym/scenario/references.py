"""Cylinder-position references with exact derivatives up to the fourth.

Every reference is a small frozen pydantic dataclass on the package's settings config
(:data:`ehagym.physics.params.CONFIG`; picklable, hashable; the range of each field is in its
type) whose :meth:`Reference.evaluate` returns the array ``[y_d, y_d', y_d'', y_d''', y_d'''']``
of shape ``(5,) + t.shape`` in ``[m, m/s, m/s^2, m/s^3, m/s^4]``, computed in closed form (no
numerical differentiation; the backstepping controllers need ``y_d''''``). ``y_d = 0`` is
mid-stroke. Each reference checks at construction that it stays inside the usable stroke
window ``|y_d| <= half_window`` (default ``L_max / 2 = 29 mm``, Table I) for all times, and raises
:class:`ValueError` otherwise.

Concrete references
-------------------
:class:`Sine`
    ``offset + A sin(2 pi f t + phase)``; the paper's ``y_1d = 29 sin(1.4 pi t) mm`` (f = 0.7 Hz)
    and ``y_2d = 29 sin(2 pi t) mm`` (f = 1 Hz) are :func:`paper_references`.
:class:`MultiSine`
    A sum of sines (window checked on ``|offset| + sum |A_k|``).
:class:`Chirp`
    ``offset + A sin(phi(t))`` with a linear frequency sweep ``f(t) = f0 + (f1 - f0) t / duration``
    (the sweep continues past ``duration``, so the signal is smooth for all ``t``).
:class:`SmoothSteps`
    Steps between levels, each transition a polynomial blend of duration ``rise_time``:
    ``"minimum_jerk"`` (degree 5, ``10 s^3 - 15 s^4 + 6 s^5``: position, velocity and acceleration
    continuous; jerk jumps at the ends of a transition, ``y''''`` is exact inside it and 0 outside),
    ``"minimum_snap"`` (degree 7: continuous up to the jerk) or ``"minimum_crackle"`` (degree 9:
    continuous up to ``y''''``). Levels are inside the window and a blend never overshoots, so the
    whole signal is.

Random references (drawn once per episode)
------------------------------------------
:class:`RandomMultiSine` (smooth random, band-limited) and :class:`RandomSteps` are
*distributions*: their :meth:`sample` draws a concrete :class:`MultiSine` / :class:`SmoothSteps`
from a :class:`numpy.random.Generator`. Concrete references also have ``sample(rng) -> self``, so
an environment treats both alike and stores the drawn, concrete reference in its episode record.

Serialization
-------------
``ref.to_dict()`` gives a plain dict ``{"type": ..., field: value, ...}`` (floats, ints, strings and
lists only); :func:`reference_from_dict` rebuilds it and raises :class:`ValueError` naming an
unknown type or key.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from numpy.polynomial import polynomial as _poly
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, field_validator, model_validator
from pydantic.dataclasses import dataclass

from ehagym.physics.params import CONFIG
from ehagym.scenario._specs import Spec, spec_from_dict

__all__ = [
    "HALF_WINDOW",
    "PRESETS",
    "Chirp",
    "MultiSine",
    "RandomMultiSine",
    "RandomSteps",
    "Reference",
    "Sine",
    "SmoothSteps",
    "paper_references",
    "preset",
    "reference_from_dict",
    "resolve_references",
]

Array = NDArray[np.float64]

#: Half of the usable stroke window ``L_max / 2`` of Table I [m].
HALF_WINDOW = 0.029
#: Relative slack of the window check (rounding only).
_WINDOW_SLACK = 1e-9

#: The paper's reference frequencies [Hz]: ``29 sin(1.4 pi t)`` mm upper arm, ``29 sin(2 pi t)`` mm forearm.
PAPER_FREQUENCIES = (0.7, 1.0)
#: The paper's reference amplitude [m].
PAPER_AMPLITUDE = 0.029

_REGISTRY: dict[str, type[Reference]] = {}


#: A finite number; one >= 0; one > 0 (the field types of the references).
Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
#: The blend profiles of :class:`SmoothSteps`.
Profile = Literal["minimum_jerk", "minimum_snap", "minimum_crackle"]


def _as_tuple(values: Any) -> Any:
    """A number or an array as a tuple (a sequence field given one value or a numpy array)."""
    if isinstance(values, int | float | np.ndarray | np.generic):
        return tuple(np.atleast_1d(np.asarray(values)).tolist())
    return values


@dataclass(config=CONFIG)
class Reference(Spec):
    """Base class of the cylinder-position references (see the module docstring).

    Attributes
    ----------
    half_window : float
        Half-width of the usable stroke window the reference must stay inside [m].
    """

    registry: ClassVar[dict[str, type]] = _REGISTRY
    half_window: float = Field(HALF_WINDOW, gt=0.0, allow_inf_nan=False, kw_only=True,
                               description="half-width of the usable stroke window [m]")

    @model_validator(mode="after")
    def _inside_the_window(self) -> Reference:
        self._validate()
        peak = self.peak()
        if peak > self.half_window * (1.0 + _WINDOW_SLACK):
            raise ValueError(
                f"{type(self).__name__} leaves the usable stroke window: its peak |y_d| is "
                f"{peak * 1e3:.3f} mm > half_window = {self.half_window * 1e3:.3f} mm"
            )
        return self

    def _validate(self) -> None:
        """Check what the field types do not (subclasses; the field ranges are in their types)."""

    def peak(self) -> float:
        """Return an upper bound of ``|y_d(t)|`` over all ``t`` [m] (exact for the built-in references)."""
        raise NotImplementedError

    def evaluate(self, t: ArrayLike) -> Array:
        """Evaluate the reference and its first four derivatives at times ``t`` [s].

        Parameters
        ----------
        t : array_like
            Times [s], any shape.

        Returns
        -------
        ndarray, shape ``(5,) + t.shape``
            ``[y_d, y_d', y_d'', y_d''', y_d'''']`` in ``[m, m/s, m/s^2, m/s^3, m/s^4]``.
        """
        raise NotImplementedError



def _sine_derivs(amp: Array, w: Array, ph: Array, t: Array) -> Array:
    """``sum_k amp_k sin(w_k t + ph_k)`` and four derivatives; amp, w, ph shape (K,), t any shape."""
    arg = w[:, None] * t.reshape(1, -1) + ph[:, None]
    s, c = np.sin(arg), np.cos(arg)
    out = np.empty((5,) + t.shape)
    out[0] = (amp[:, None] * s).sum(axis=0).reshape(t.shape)
    out[1] = (amp[:, None] * w[:, None] * c).sum(axis=0).reshape(t.shape)
    out[2] = (-amp[:, None] * w[:, None] ** 2 * s).sum(axis=0).reshape(t.shape)
    out[3] = (-amp[:, None] * w[:, None] ** 3 * c).sum(axis=0).reshape(t.shape)
    out[4] = (amp[:, None] * w[:, None] ** 4 * s).sum(axis=0).reshape(t.shape)
    return out


@dataclass(config=CONFIG)
class Sine(Reference):
    """Sinusoid ``offset + amplitude sin(2 pi frequency t + phase)``.

    Attributes
    ----------
    amplitude : float
        Amplitude [m] (paper: 0.029 m).
    frequency : float
        Frequency [Hz] (paper: 0.7 Hz upper arm / single EHA, 1 Hz forearm).
    phase : float
        Phase at ``t = 0`` [rad].
    offset : float
        Centre position from mid-stroke [m].
    """

    kind: ClassVar[str] = "sine"
    amplitude: Finite = PAPER_AMPLITUDE
    frequency: NonNeg = PAPER_FREQUENCIES[0]
    phase: Finite = 0.0
    offset: Finite = 0.0

    def peak(self) -> float:  # noqa: D102
        return abs(self.offset) + abs(self.amplitude)

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        t = np.asarray(t, dtype=float)
        w = 2.0 * math.pi * self.frequency
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        a = self.amplitude
        return np.stack([self.offset + a * s, a * w * c, -a * w**2 * s, -a * w**3 * c, a * w**4 * s])


@dataclass(config=CONFIG)
class MultiSine(Reference):
    """Sum of sines ``offset + sum_k A_k sin(2 pi f_k t + phase_k)``.

    Attributes
    ----------
    amplitudes : tuple of float
        Amplitudes ``A_k`` [m].
    frequencies : tuple of float
        Frequencies ``f_k`` [Hz], same length.
    phases : tuple of float
        Phases ``phase_k`` [rad], same length (default all zero).
    offset : float
        Centre position [m].
    """

    kind: ClassVar[str] = "multisine"
    amplitudes: tuple[Finite, ...] = (0.012, 0.008, 0.005)
    frequencies: tuple[NonNeg, ...] = (0.3, 0.7, 1.3)
    phases: tuple[Finite, ...] = ()
    offset: Finite = 0.0

    _tuples = field_validator("amplitudes", "frequencies", "phases", mode="before")(_as_tuple)

    def _validate(self) -> None:
        n = len(self.amplitudes)
        if not self.phases:
            object.__setattr__(self, "phases", (0.0,) * n)
        if n == 0 or len(self.frequencies) != n or len(self.phases) != n:
            raise ValueError(
                "MultiSine needs amplitudes, frequencies and phases of one non-zero length, got "
                f"{len(self.amplitudes)}, {len(self.frequencies)}, {len(self.phases)}"
            )

    def peak(self) -> float:  # noqa: D102
        return abs(self.offset) + float(np.sum(np.abs(self.amplitudes)))

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        t = np.asarray(t, dtype=float)
        out = _sine_derivs(
            np.asarray(self.amplitudes),
            2.0 * math.pi * np.asarray(self.frequencies),
            np.asarray(self.phases),
            t,
        )
        out[0] += self.offset
        return out


@dataclass(config=CONFIG)
class Chirp(Reference):
    """Linear chirp ``offset + amplitude sin(phi(t))``, ``phi' = 2 pi (f0 + (f1 - f0) t / duration)``.

    Attributes
    ----------
    amplitude : float
        Amplitude [m].
    f0 : float
        Instantaneous frequency at ``t = 0`` [Hz].
    f1 : float
        Instantaneous frequency at ``t = duration`` [Hz] (the sweep goes on at the same rate after).
    duration : float
        Sweep time from ``f0`` to ``f1`` [s].
    phase : float
        Phase at ``t = 0`` [rad].
    offset : float
        Centre position [m].
    """

    kind: ClassVar[str] = "chirp"
    amplitude: Finite = 0.01
    f0: NonNeg = 0.1
    f1: NonNeg = 2.0
    duration: Positive = 10.0
    phase: Finite = 0.0
    offset: Finite = 0.0

    def peak(self) -> float:  # noqa: D102
        return abs(self.offset) + abs(self.amplitude)

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        t = np.asarray(t, dtype=float)
        k = (self.f1 - self.f0) / self.duration
        phi = 2.0 * math.pi * (self.f0 * t + 0.5 * k * t * t) + self.phase
        w = 2.0 * math.pi * (self.f0 + k * t)  # phi'
        a = 2.0 * math.pi * k  # phi'' (phi''' = 0)
        s, c = np.sin(phi), np.cos(phi)
        amp = self.amplitude
        return np.stack(
            [
                self.offset + amp * s,
                amp * c * w,
                amp * (c * a - s * w * w),
                -amp * (c * w**3 + 3.0 * s * w * a),
                amp * (s * w**4 - 6.0 * c * w * w * a - 3.0 * s * a * a),
            ]
        )


#: Blend polynomials ``P(s)`` on ``s in [0, 1]`` (coefficients, lowest power first).
_PROFILES: dict[str, tuple[float, ...]] = {
    "minimum_jerk": (0, 0, 0, 10, -15, 6),
    "minimum_snap": (0, 0, 0, 0, 35, -84, 70, -20),
    "minimum_crackle": (0, 0, 0, 0, 0, 126, -420, 540, -315, 70),
}


@dataclass(config=CONFIG)
class SmoothSteps(Reference):
    """Steps from ``initial`` to ``levels[j]`` starting at ``times[j]``, each blended over ``rise_time``.

    ``y_d(t) = initial + sum_j (levels[j] - levels[j-1]) P((t - times[j]) / rise_time)`` with
    ``levels[-1] = initial`` and ``P`` the blend polynomial of ``profile`` (0 before, 1 after the
    transition). Transitions may overlap (the result is then a convex combination of the levels).

    Attributes
    ----------
    times : tuple of float
        Start times of the transitions [s], strictly increasing, ``>= 0``.
    levels : tuple of float
        Target levels [m], one per transition.
    rise_time : float
        Duration of each transition [s].
    initial : float
        Level before the first transition [m].
    profile : str
        ``"minimum_jerk"`` (default), ``"minimum_snap"`` or ``"minimum_crackle"``.
    """

    kind: ClassVar[str] = "steps"
    times: tuple[Finite, ...] = (1.0, 3.0, 5.0, 7.0)
    levels: tuple[Finite, ...] = (0.015, -0.015, 0.025, 0.0)
    rise_time: Positive = 0.5
    initial: Finite = 0.0
    profile: Profile = "minimum_jerk"

    _tuples = field_validator("times", "levels", mode="before")(_as_tuple)

    def _validate(self) -> None:
        if len(self.times) != len(self.levels):
            raise ValueError(
                f"SmoothSteps needs one level per time, got {len(self.times)} times, "
                f"{len(self.levels)} levels"
            )
        if len(self.times) and (self.times[0] < 0.0 or np.any(np.diff(self.times) <= 0.0)):
            raise ValueError(f"SmoothSteps.times must be >= 0 and strictly increasing, got {self.times}")

    def peak(self) -> float:  # noqa: D102
        return max([abs(self.initial)] + [abs(v) for v in self.levels])

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        t = np.asarray(t, dtype=float)
        out = np.zeros((5,) + t.shape)
        out[0] = self.initial
        c0 = np.asarray(_PROFILES[self.profile], dtype=float)
        coefs = [c0]
        for _ in range(4):
            coefs.append(_poly.polyder(coefs[-1]))
        prev = self.initial
        T = self.rise_time
        for t_j, level in zip(self.times, self.levels, strict=True):
            delta = level - prev
            prev = level
            s = (t - t_j) / T
            inside = (s > 0.0) & (s < 1.0)
            sc = np.clip(s, 0.0, 1.0)
            out[0] += delta * np.where(s >= 1.0, 1.0, np.where(inside, _poly.polyval(sc, c0), 0.0))
            for k in range(1, 5):
                out[k] += np.where(inside, delta * _poly.polyval(sc, coefs[k]) / T**k, 0.0)
        return out


@dataclass(config=CONFIG)
class RandomMultiSine(Reference):
    """Smooth random reference: a band-limited multi-sine drawn per episode.

    :meth:`sample` draws ``n_components`` frequencies uniformly in ``[f_min, f_max]``, phases
    uniformly in ``[0, 2 pi)``, raw amplitudes uniformly in ``[0.2, 1]`` divided by ``f / f_min``
    (a falling spectrum keeps the accelerations moderate), and scales them so that
    ``sum |A_k|`` equals a peak drawn uniformly in ``[peak_min, peak_max]``.

    Attributes
    ----------
    n_components : int
        Number of sines.
    f_min, f_max : float
        Frequency band [Hz].
    peak_min, peak_max : float
        Range of the peak excursion ``sum |A_k|`` [m] (at most ``half_window``).
    """

    kind: ClassVar[str] = "random_multisine"
    n_components: int = Field(5, ge=1)
    f_min: Positive = 0.1
    f_max: Positive = 1.5
    peak_min: Positive = 0.010
    peak_max: Positive = 0.027

    def _validate(self) -> None:
        if not 0.0 < self.f_min <= self.f_max:
            raise ValueError(f"RandomMultiSine needs 0 < f_min <= f_max, got {self.f_min}, {self.f_max}")
        if not 0.0 < self.peak_min <= self.peak_max:
            raise ValueError(
                f"RandomMultiSine needs 0 < peak_min <= peak_max, got {self.peak_min}, {self.peak_max}"
            )

    def peak(self) -> float:  # noqa: D102
        return self.peak_max

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        raise TypeError("RandomMultiSine is a distribution: call sample(rng) to get a reference")

    def sample(self, rng: np.random.Generator) -> MultiSine:  # noqa: D102
        n = int(self.n_components)
        f = rng.uniform(self.f_min, self.f_max, size=n)
        ph = rng.uniform(0.0, 2.0 * math.pi, size=n)
        raw = rng.uniform(0.2, 1.0, size=n) / (f / self.f_min)
        peak = rng.uniform(self.peak_min, self.peak_max)
        amp = raw * (peak / raw.sum())
        return MultiSine(
            amplitudes=tuple(amp.tolist()),
            frequencies=tuple(f.tolist()),
            phases=tuple(ph.tolist()),
            offset=0.0,
            half_window=self.half_window,
        )


@dataclass(config=CONFIG)
class RandomSteps(Reference):
    """Random smoothed steps drawn per episode.

    :meth:`sample` places ``n_steps`` transitions at ``t_start + j * interval`` (jittered
    uniformly by up to ``jitter`` s) to levels drawn uniformly in ``+-max_level``.

    Attributes
    ----------
    n_steps : int
        Number of transitions.
    t_start : float
        Time of the first transition [s].
    interval : float
        Nominal spacing of the transitions [s] (must exceed ``2 * jitter``).
    jitter : float
        Largest random shift of each transition time [s].
    max_level : float
        Largest level magnitude [m].
    rise_time : float
        Duration of each transition [s].
    profile : str
        Blend profile (see :class:`SmoothSteps`).
    """

    kind: ClassVar[str] = "random_steps"
    n_steps: int = Field(5, ge=1)
    t_start: Finite = 1.0
    interval: Finite = 1.6
    jitter: Finite = 0.3
    max_level: Finite = 0.025
    rise_time: Positive = 0.4
    profile: Profile = "minimum_jerk"

    def _validate(self) -> None:
        if not (self.interval > 2.0 * self.jitter >= 0.0) or self.t_start < self.jitter:
            raise ValueError("RandomSteps needs interval > 2 jitter >= 0 and t_start >= jitter")

    def peak(self) -> float:  # noqa: D102
        return abs(self.max_level)

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        raise TypeError("RandomSteps is a distribution: call sample(rng) to get a reference")

    def sample(self, rng: np.random.Generator) -> SmoothSteps:  # noqa: D102
        n = int(self.n_steps)
        times = self.t_start + self.interval * np.arange(n) + rng.uniform(-self.jitter, self.jitter, size=n)
        levels = rng.uniform(-self.max_level, self.max_level, size=n)
        return SmoothSteps(
            times=tuple(times.tolist()),
            levels=tuple(levels.tolist()),
            rise_time=self.rise_time,
            initial=0.0,
            profile=self.profile,
            half_window=self.half_window,
        )


def reference_from_dict(data: dict[str, Any] | Reference) -> Reference:
    """Rebuild a reference from :meth:`Reference.to_dict` output (or pass a reference through).

    Raises
    ------
    ValueError
        If ``data`` is not a mapping, its ``"type"`` is unknown, or a key is not a field of that type.
    """
    if isinstance(data, Reference):
        return data
    return spec_from_dict(data, _REGISTRY, "reference")


def paper_references(n_actuators: int = 2, half_window: float = HALF_WINDOW) -> tuple[Sine, ...]:
    """Return the paper's references: ``29 sin(1.4 pi t)`` mm (actuator 0), ``29 sin(2 pi t)`` mm (1)."""
    if n_actuators not in (1, 2):
        raise ValueError(f"n_actuators must be 1 or 2, got {n_actuators}")
    amp = min(PAPER_AMPLITUDE, half_window)
    return tuple(
        Sine(amplitude=amp, frequency=PAPER_FREQUENCIES[i], half_window=half_window)
        for i in range(n_actuators)
    )


def _presets(n: int, hw: float) -> dict[str, tuple[Reference, ...]]:
    s = hw / HALF_WINDOW  # scale the presets with the window
    return {
        "paper": paper_references(n, hw),
        "sine": paper_references(n, hw),
        "steps": tuple(
            SmoothSteps(levels=tuple(v * s for v in lv), half_window=hw)
            for lv in ((0.015, -0.015, 0.025, 0.0), (-0.01, 0.02, -0.02, 0.0))[:n]
        ),
        "chirp": tuple(
            Chirp(amplitude=0.01 * s, f0=0.1, f1=f1, duration=10.0, half_window=hw) for f1 in (2.0, 1.5)[:n]
        ),
        "multisine": tuple(
            MultiSine(amplitudes=tuple(a * s for a in amps), frequencies=fr, half_window=hw)
            for amps, fr in (
                ((0.012, 0.008, 0.005), (0.3, 0.7, 1.3)),
                ((0.010, 0.008, 0.004), (0.4, 0.9, 1.6)),
            )[:n]
        ),
        "random": tuple(
            RandomMultiSine(peak_min=0.010 * s, peak_max=0.027 * s, half_window=hw) for _ in range(n)
        ),
        "random_steps": tuple(RandomSteps(max_level=0.025 * s, half_window=hw) for _ in range(n)),
    }


#: Names accepted by :func:`preset`.
PRESETS = ("paper", "sine", "steps", "chirp", "multisine", "random", "random_steps")


def preset(name: str, n_actuators: int, half_window: float = HALF_WINDOW) -> tuple[Reference, ...]:
    """Named reference set, one reference (or distribution) per actuator.

    ``"paper"`` / ``"sine"``: the paper's sines (0.7 Hz, 1 Hz, 29 mm); ``"steps"``: fixed
    minimum-jerk steps; ``"chirp"``: 10 mm, 0.1 Hz to 2 Hz (forearm 1.5 Hz) over 10 s;
    ``"multisine"``: fixed three-tone signals; ``"random"``: :class:`RandomMultiSine`;
    ``"random_steps"``: :class:`RandomSteps`.
    """
    table = _presets(n_actuators, half_window)
    if name not in table:
        raise ValueError(f"unknown reference preset {name!r}; choose one of {list(PRESETS)}")
    return table[name]


def resolve_references(spec: Any, n_actuators: int, half_window: float) -> tuple[Reference, ...]:
    """Resolve an env's ``reference`` argument into one reference (or distribution) per actuator.

    ``None`` -> the paper's sines; a preset name (:data:`ehagym.scenario.references.PRESETS`);
    a :class:`~ehagym.scenario.references.Reference` or its dict (used for every actuator); or a
    sequence of ``n_actuators`` of those.
    """
    if spec is None:
        spec = "paper"
    if isinstance(spec, str):
        return preset(spec, n_actuators, half_window)
    if isinstance(spec, Reference | dict):
        return (reference_from_dict(spec),) * n_actuators
    if isinstance(spec, Sequence):
        if len(spec) != n_actuators:
            raise ValueError(f"reference: need one per actuator ({n_actuators}), got {len(spec)}")
        return tuple(reference_from_dict(s) for s in spec)
    raise ValueError(
        f"reference must be None, a preset name {list(PRESETS)}, a Reference, a dict or a sequence "
        f"of them, got {type(spec).__name__}"
    )
