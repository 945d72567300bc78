"""External loads as picklable time functions: the single EHA's ``F_L(t)`` and the arm's tip force.

A scalar load spec's :meth:`Load.evaluate` returns the force [N] at times ``t`` (shape
``t.shape``). :class:`VectorLoad` stacks scalar specs into a vector-valued force (the arm's
world-frame tip force ``(f_x, f_y)``, shape ``(2,) + t.shape``). Specs are frozen pydantic
dataclasses (the range of each field in its type; :data:`ehagym.physics.params.CONFIG`);
``to_dict`` / :func:`load_from_dict` round-trip them through plain dicts (unknown types or keys
and bad values raise :class:`ehagym.physics.params.SpecError` naming them). Random specs
(:class:`RandomLoad`) are distributions whose ``sample(rng)`` returns a concrete spec; concrete
specs return themselves.

One family serves both envs: the single EHA's ``F_L`` is a scalar load, the arm's tip force a
two-component :class:`VectorLoad` (the randomized tip loads of
:mod:`ehagym.scenario.randomization` are drawn as such: constant, step, sine or
:class:`SineSumLoad` components). Episode records of version 1 wrote the arm's drawn tip load as
``{"kind": ...}``; :func:`tip_load_from_v1` reads that form into the same load.

Sign conventions
----------------
* Single EHA: ``F_L`` opposes extension, as in eq. (4): ``m y'' = p_a A_a - p_b A_b - K y - b y' - F_L``.
  The default is the paper-like ``F_L = 300 + 100 sin(2 pi t)`` N (:data:`DEFAULT_EHA_LOAD`).
* Arm: the tip force is applied to the payload in the world frame (``y`` up), see
  :mod:`ehagym.physics.coupled`.

The module also gives the single EHA's inverse dynamics, :func:`eha_load_pressure` and
:func:`eha_feasibility_margin`: the load pressure ``x3bar = p_a - v p_b`` a reference needs and
its smallest distance to the Remark-4 bounds (the arm's counterpart is
:mod:`ehagym.scenario.feasibility`).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, field_validator, model_validator
from pydantic.dataclasses import dataclass

from ehagym.physics.params import CONFIG, EHAParams, SpecError
from ehagym.scenario._specs import Spec, spec_from_dict

__all__ = [
    "DEFAULT_EHA_LOAD",
    "NO_TIP_LOAD",
    "ConstantLoad",
    "Load",
    "RandomLoad",
    "SineLoad",
    "SineSumLoad",
    "StepLoad",
    "SumLoad",
    "VectorLoad",
    "eha_feasibility_margin",
    "eha_load_pressure",
    "load_from_dict",
    "tip_load",
    "tip_load_from_v1",
]

Array = NDArray[np.float64]
_REGISTRY: dict[str, type[Load]] = {}
#: A finite force, time or phase; one >= 0 (the field types of the loads).
Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


def _loads(values: Any) -> Any:
    """The terms of a composite load: specs (or their dicts) as loads."""
    return tuple(load_from_dict(x) for x in values) if isinstance(values, list | tuple) else values


@dataclass(config=CONFIG)
class Load(Spec):
    """Base class of the load specs (see the module docstring)."""

    registry: ClassVar[dict[str, type]] = _REGISTRY

    @model_validator(mode="after")
    def _checked(self) -> Load:
        self._validate()
        return self

    def _validate(self) -> None:
        """Check what the field types do not (subclasses; the field ranges are in their types)."""

    @property
    def dim(self) -> int:
        """Number of force components (1 for scalar loads)."""
        return 1

    def evaluate(self, t: ArrayLike) -> Array:
        """Force at times ``t`` [s]: shape ``t.shape`` [N] (``(dim,) + t.shape`` for vector loads)."""
        raise NotImplementedError


@dataclass(config=CONFIG)
class ConstantLoad(Load):
    """Constant force.

    Attributes
    ----------
    value : float
        Force [N].
    """

    kind: ClassVar[str] = "constant"
    value: Finite = 0.0

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        return np.full(np.shape(t), float(self.value))


@dataclass(config=CONFIG)
class SineLoad(Load):
    """Sinusoidal force ``offset + amplitude sin(2 pi frequency t + phase)``.

    Attributes
    ----------
    offset : float
        Mean force [N] (default 300 N).
    amplitude : float
        Amplitude [N] (default 100 N).
    frequency : float
        Frequency [Hz] (default 1 Hz).
    phase : float
        Phase at ``t = 0`` [rad].
    """

    kind: ClassVar[str] = "sine"
    offset: Finite = 300.0
    amplitude: Finite = 100.0
    frequency: NonNeg = 1.0
    phase: Finite = 0.0

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        t = np.asarray(t, dtype=float)
        return self.offset + self.amplitude * np.sin(2.0 * math.pi * self.frequency * t + self.phase)


@dataclass(config=CONFIG)
class SineSumLoad(Load):
    """Sum of sines ``sum_k amplitudes_k sin(2 pi frequencies_k t + phases_k)`` (a smooth random force).

    Attributes
    ----------
    amplitudes : tuple of float
        Amplitude of each sine [N].
    frequencies : tuple of float
        Frequency of each sine [Hz].
    phases : tuple of float
        Phase of each sine at ``t = 0`` [rad].
    """

    kind: ClassVar[str] = "sine_sum"
    amplitudes: tuple[Finite, ...] = ()
    frequencies: tuple[NonNeg, ...] = ()
    phases: tuple[Finite, ...] = ()

    def _validate(self) -> None:
        if not len(self.amplitudes) == len(self.frequencies) == len(self.phases):
            raise ValueError("SineSumLoad needs as many frequencies and phases as amplitudes")

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        t = np.asarray(t, dtype=float)
        a = np.asarray(self.amplitudes, dtype=float)
        f = np.asarray(self.frequencies, dtype=float)
        ph = np.asarray(self.phases, dtype=float)
        return (a * np.sin(2.0 * math.pi * f * t[..., None] + ph)).sum(axis=-1)


@dataclass(config=CONFIG)
class StepLoad(Load):
    """Force stepping from ``before`` to ``after`` at ``time``, blended over ``rise_time`` (minimum jerk).

    Attributes
    ----------
    time : float
        Start of the step [s].
    before, after : float
        Force before and after the step [N].
    rise_time : float
        Blend duration [s] (``10 s^3 - 15 s^4 + 6 s^5``); 0 gives a hard step.
    """

    kind: ClassVar[str] = "step"
    time: Finite = 5.0
    before: Finite = 0.0
    after: Finite = 100.0
    rise_time: NonNeg = 0.01

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        t = np.asarray(t, dtype=float)
        if self.rise_time == 0.0:
            blend = (t >= self.time).astype(float)
        else:
            s = np.clip((t - self.time) / self.rise_time, 0.0, 1.0)
            blend = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        return self.before + (self.after - self.before) * blend


@dataclass(config=CONFIG)
class SumLoad(Load):
    """Sum of scalar loads.

    Attributes
    ----------
    terms : tuple of Load
        The scalar loads added together.
    """

    kind: ClassVar[str] = "sum"
    terms: tuple[Load, ...] = ()

    _as_loads = field_validator("terms", mode="before")(_loads)

    def _validate(self) -> None:
        if any(x.dim != 1 for x in self.terms):
            raise ValueError("SumLoad terms must be scalar loads")

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        out = np.zeros(np.shape(t))
        for x in self.terms:
            out = out + x.evaluate(t)
        return out

    def sample(self, rng: np.random.Generator) -> SumLoad:  # noqa: D102
        return SumLoad(terms=tuple(x.sample(rng) for x in self.terms))


@dataclass(config=CONFIG)
class RandomLoad(Load):
    """Distribution of single-EHA loads ``offset + amplitude sin(2 pi f t + phase)``, drawn per episode.

    Each quantity is uniform in its range; the phase is uniform in ``[0, 2 pi)``.

    Attributes
    ----------
    offset : tuple of float
        Range of the mean force [N] (default 200..400 N).
    amplitude : tuple of float
        Range of the amplitude [N] (default 50..150 N).
    frequency : tuple of float
        Range of the frequency [Hz] (default 0.5..2 Hz).
    """

    kind: ClassVar[str] = "random_sine"
    offset: tuple[Finite, Finite] = (200.0, 400.0)
    amplitude: tuple[Finite, Finite] = (50.0, 150.0)
    frequency: tuple[NonNeg, NonNeg] = (0.5, 2.0)

    def _validate(self) -> None:
        for name in ("offset", "amplitude", "frequency"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"RandomLoad.{name} must be a (low, high) range, got {(lo, hi)}")

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        raise TypeError("RandomLoad is a distribution: call sample(rng) to get a load")

    def sample(self, rng: np.random.Generator) -> SineLoad:  # noqa: D102
        return SineLoad(
            offset=float(rng.uniform(*self.offset)),
            amplitude=float(rng.uniform(*self.amplitude)),
            frequency=float(rng.uniform(*self.frequency)),
            phase=float(rng.uniform(0.0, 2.0 * math.pi)),
        )


@dataclass(config=CONFIG)
class VectorLoad(Load):
    """Vector-valued force whose components are scalar loads (the arm's tip force ``(f_x, f_y)``).

    Attributes
    ----------
    components : tuple of Load
        One scalar load per component [N].
    """

    kind: ClassVar[str] = "vector"
    components: tuple[Load, ...] = (ConstantLoad(), ConstantLoad())

    _as_loads = field_validator("components", mode="before")(_loads)

    def _validate(self) -> None:
        if not self.components or any(c.dim != 1 for c in self.components):
            raise ValueError("VectorLoad needs at least one scalar component")

    @property
    def dim(self) -> int:  # noqa: D102
        return len(self.components)

    def evaluate(self, t: ArrayLike) -> Array:  # noqa: D102
        return np.stack([c.evaluate(t) for c in self.components])

    def sample(self, rng: np.random.Generator) -> VectorLoad:  # noqa: D102
        return VectorLoad(components=tuple(c.sample(rng) for c in self.components))


#: The single EHA's default external load ``F_L = 300 + 100 sin(2 pi t)`` N.
DEFAULT_EHA_LOAD = SineLoad(offset=300.0, amplitude=100.0, frequency=1.0, phase=0.0)


def load_from_dict(data: dict[str, Any] | Load) -> Load:
    """Rebuild a load from :meth:`Load.to_dict` output (loads pass through).

    Raises
    ------
    ValueError
        If the ``"type"`` is unknown or a key is not a field of that type.
    """
    if isinstance(data, Load):
        return data
    return spec_from_dict(data, _REGISTRY, "load")


# ---- the arm's tip force -----------------------------------------------------------------------
#: No tip force: the arm's load when none is given and not randomized.
NO_TIP_LOAD = VectorLoad(components=(ConstantLoad(0.0), ConstantLoad(0.0)))


def tip_load(spec: Any) -> Load | None:
    """Resolve an arm's ``tip_load``: None, a two-component :class:`Load` or its dict.

    Raises
    ------
    ValueError
        On anything else, or a load of another dimension.
    """
    if spec is None:
        return None
    if isinstance(spec, dict | Load):
        load = load_from_dict(spec)
        if load.dim != 2:
            raise ValueError("tip_load: a load of two components is needed (a VectorLoad of (f_x, f_y))")
        return load
    raise ValueError(f"tip_load must be None, a VectorLoad of (f_x, f_y) or its dict, got {spec!r}")


#: Keys of each kind of the ``{"kind": ...}`` tip loads of version-1 episode records.
_V1_TIP_KEYS: dict[str, tuple[str, ...]] = {
    "none": (),
    "constant": ("fx", "fy"),
    "step": ("fx", "fy", "t_step"),
    "sinusoid": ("fx", "fy", "frequency", "phase"),
    "smooth_random": ("amp_x", "freq_x", "phase_x", "amp_y", "freq_y", "phase_y"),
}


def tip_load_from_v1(data: dict[str, Any]) -> VectorLoad:
    """The tip load a version-1 episode record wrote as ``{"kind": ...}``, as the :class:`VectorLoad` it was.

    ``none``; ``constant`` (``fx``, ``fy`` [N]); ``step`` (``fx``, ``fy`` from ``t_step`` [s] on,
    a hard step); ``sinusoid`` (``(fx, fy) sin(2 pi frequency t + phase)``); ``smooth_random`` (per
    axis ``sum_k amp_k sin(2 pi freq_k t + phase_k)``). The forces are the same numbers.

    Raises
    ------
    SpecError
        On an unknown kind or a missing or unknown key.
    """
    kind = data.get("kind") if isinstance(data, dict) else None
    if kind not in _V1_TIP_KEYS:
        raise SpecError(f"a version-1 tip load needs 'kind' one of {list(_V1_TIP_KEYS)}, got {data!r}")
    want = set(_V1_TIP_KEYS[kind])
    if set(data) - {"kind"} != want:
        raise SpecError(f"a version-1 tip load of kind {kind!r} has the keys {sorted(want)}, got {data!r}")
    if kind == "none":
        return NO_TIP_LOAD
    if kind == "smooth_random":
        return VectorLoad(components=tuple(
            SineSumLoad(amplitudes=data[f"amp_{ax}"], frequencies=data[f"freq_{ax}"],
                        phases=data[f"phase_{ax}"])
            for ax in ("x", "y")))
    f = (data["fx"], data["fy"])
    if kind == "constant":
        return VectorLoad(components=tuple(ConstantLoad(v) for v in f))
    if kind == "step":
        return VectorLoad(components=tuple(
            StepLoad(time=data["t_step"], before=0.0, after=v, rise_time=0.0) for v in f))
    return VectorLoad(components=tuple(
        SineLoad(offset=0.0, amplitude=v, frequency=data["frequency"], phase=data["phase"]) for v in f))


# ---- single-EHA inverse dynamics ---------------------------------------------------------------
def eha_load_pressure(t: ArrayLike, reference: Any, load: Load, params: EHAParams) -> Array:
    """Load pressure ``x3bar = p_a - v p_b`` [Pa] the single EHA needs to follow ``reference``.

    From eq. (4) with the piston on the reference: ``A_a x3bar = m y_d'' + b y_d' + K y_d + F_L``.

    Parameters
    ----------
    t : array_like
        Times [s].
    reference : Reference
        A concrete reference (``evaluate(t) -> (5,) + t.shape``).
    load : Load
        The scalar external load ``F_L`` [N].
    params : EHAParams
        The (true) plant.
    """
    t = np.asarray(t, dtype=float)
    r = reference.evaluate(t)
    force = params.m * r[2] + params.b * r[1] + params.K * r[0] + load.evaluate(t)
    return force / params.A_a


def eha_feasibility_margin(
    reference: Any, load: Load, params: EHAParams, t_end: float = 10.0, dt: float = 2e-3
) -> float:
    """Smallest distance [Pa] of the needed load pressure to the Remark-4 bounds over ``[0, t_end]``.

    Positive: the reference is reachable with chamber pressures inside ``[p_r, p_s]``; negative: no
    controller can follow it. Sampled every ``dt`` [s].
    """
    t = np.arange(0.0, t_end + 0.5 * dt, dt)
    x3 = eha_load_pressure(t, reference, load, params)
    lo, hi = params.x3bar_bounds
    return float(min(hi - x3.max(), x3.min() - lo))
