"""References: exact derivatives up to the fourth, the stroke window, serialization, random draws."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from ehagym.scenario import references as R

CONCRETE = [
    R.Sine(amplitude=0.029, frequency=0.7),
    R.Sine(amplitude=0.01, frequency=1.3, phase=0.4, offset=-0.015),
    R.MultiSine(
        amplitudes=(0.01, 0.008, 0.004), frequencies=(0.3, 0.9, 1.7), phases=(0.1, 1.0, 2.0), offset=0.005
    ),
    R.Chirp(amplitude=0.012, f0=0.2, f1=2.5, duration=5.0, phase=0.3, offset=0.01),
    R.SmoothSteps(times=(0.5, 1.2, 2.0), levels=(0.02, -0.02, 0.0), rise_time=0.4, profile="minimum_jerk"),
    R.SmoothSteps(times=(0.5, 0.7), levels=(0.02, -0.025), rise_time=0.5, profile="minimum_snap"),
    R.SmoothSteps(times=(0.5, 1.5), levels=(-0.02, 0.01), rise_time=0.6, profile="minimum_crackle"),
]


def _grid(ref: R.Reference) -> np.ndarray:
    # avoid the knots of the piecewise references, where the highest derivatives may jump
    t = np.linspace(0.013, 4.987, 3001)
    if isinstance(ref, R.SmoothSteps):
        knots = np.concatenate([np.asarray(ref.times), np.asarray(ref.times) + ref.rise_time])
        t = t[np.min(np.abs(t[:, None] - knots[None, :]), axis=1) > 1e-3]
    return t


@pytest.mark.parametrize("ref", CONCRETE, ids=[f"{type(r).__name__}-{i}" for i, r in enumerate(CONCRETE)])
def test_derivatives_are_exact(ref: R.Reference) -> None:
    t = _grid(ref)
    h = 1e-6
    d = ref.evaluate(t)
    assert d.shape == (5,) + t.shape
    fd = (ref.evaluate(t + h) - ref.evaluate(t - h)) / (2 * h)  # central difference of each level
    for k in range(4):
        scale = np.abs(d[k + 1]).max() + 1e-12
        err = np.abs(fd[k] - d[k + 1]).max()
        assert err < 1e-5 * scale + 1e-9, (k, err, scale)


def test_derivatives_match_closed_form_sine() -> None:
    ref = R.Sine(amplitude=0.029, frequency=0.7)
    t = np.linspace(0, 3, 101)
    w = 1.4 * np.pi
    d = ref.evaluate(t)
    np.testing.assert_allclose(d[0], 0.029 * np.sin(w * t), atol=1e-15)
    np.testing.assert_allclose(d[4], 0.029 * w**4 * np.sin(w * t), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("ref", CONCRETE, ids=[f"{type(r).__name__}-{i}" for i, r in enumerate(CONCRETE)])
def test_inside_the_window(ref: R.Reference) -> None:
    t = np.linspace(0.0, 20.0, 200001)
    assert np.abs(ref.evaluate(t)[0]).max() <= R.HALF_WINDOW * (1 + 1e-9)


def test_leaving_the_window_raises() -> None:
    with pytest.raises(ValueError, match="stroke window"):
        R.Sine(amplitude=0.03)
    with pytest.raises(ValueError, match="stroke window"):
        R.MultiSine(amplitudes=(0.02, 0.01), frequencies=(0.5, 1.0))
    with pytest.raises(ValueError, match="stroke window"):
        R.SmoothSteps(times=(1.0,), levels=(0.03,))
    with pytest.raises(ValueError, match="stroke window"):
        R.Chirp(amplitude=0.02, offset=0.01)
    # a smaller window is honoured
    with pytest.raises(ValueError, match="stroke window"):
        R.Sine(amplitude=0.02, half_window=0.01)


def test_bad_fields_raise() -> None:
    with pytest.raises(ValueError, match="profile"):
        R.SmoothSteps(profile="cubic")
    with pytest.raises(ValueError, match="strictly increasing"):
        R.SmoothSteps(times=(2.0, 1.0), levels=(0.0, 0.01))
    with pytest.raises(ValueError, match="finite"):
        R.Sine(amplitude=float("nan"))
    with pytest.raises(ValueError, match="length"):
        R.MultiSine(amplitudes=(0.01,), frequencies=(0.1, 0.2))


def test_steps_blend_continuity() -> None:
    """minimum_jerk is C2, minimum_snap C3, minimum_crackle C4 at the ends of a transition."""
    eps = 1e-9
    for profile, order in (("minimum_jerk", 2), ("minimum_snap", 3), ("minimum_crackle", 4)):
        ref = R.SmoothSteps(times=(1.0,), levels=(0.02,), rise_time=0.5, profile=profile)
        for knot in (1.0, 1.5):
            lo, hi = ref.evaluate(np.array([knot - eps])), ref.evaluate(np.array([knot + eps]))
            for k in range(order + 1):
                assert abs(lo[k, 0] - hi[k, 0]) < 1e-5 * (1 + abs(lo[k, 0])), (profile, knot, k)
            if order < 4:  # the next derivative jumps at the start
                lo, hi = ref.evaluate(np.array([1.0 - eps])), ref.evaluate(np.array([1.0 + eps]))
                assert abs(lo[order + 1, 0] - hi[order + 1, 0]) > 1.0
    ref = R.SmoothSteps(times=(1.0,), levels=(0.02,), rise_time=0.5)
    assert ref.evaluate(np.array([0.5]))[0, 0] == 0.0
    assert ref.evaluate(np.array([2.0]))[0, 0] == pytest.approx(0.02)
    assert ref.evaluate(np.array([1.25]))[0, 0] == pytest.approx(0.01)


@pytest.mark.parametrize("name", R.PRESETS)
def test_presets_roundtrip_and_pickle(name: str) -> None:
    for n in (1, 2):
        refs = R.preset(name, n)
        assert len(refs) == n
        rng = np.random.default_rng(5)
        for ref in refs:
            concrete = ref.sample(rng)
            d = concrete.to_dict()
            assert R.reference_from_dict(d) == concrete
            assert pickle.loads(pickle.dumps(concrete)) == concrete
            vals = concrete.evaluate(np.linspace(0, 10, 2001))
            assert np.all(np.isfinite(vals))
            assert np.abs(vals[0]).max() <= R.HALF_WINDOW * (1 + 1e-9)


def test_random_references_deterministic_and_varied() -> None:
    for dist in (R.RandomMultiSine(), R.RandomSteps()):
        a = dist.sample(np.random.default_rng(3))
        b = dist.sample(np.random.default_rng(3))
        c = dist.sample(np.random.default_rng(4))
        assert a == b and a != c
        with pytest.raises(TypeError, match="distribution"):
            dist.evaluate(np.zeros(3))
    draws = [R.RandomMultiSine().sample(np.random.default_rng(s)) for s in range(50)]
    peaks = [d.peak() for d in draws]
    assert min(peaks) >= 0.010 - 1e-12 and max(peaks) <= 0.027 + 1e-12


def test_from_dict_errors_name_the_key() -> None:
    with pytest.raises(ValueError, match="'type' must be one of"):
        R.reference_from_dict({"type": "square"})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['amp'\]"):
        R.reference_from_dict({"type": "sine", "amp": 0.01})
    with pytest.raises(ValueError, match="unknown reference preset"):
        R.preset("triangle", 1)


def test_paper_references() -> None:
    up, fore = R.paper_references(2)
    assert (up.amplitude, up.frequency, fore.frequency) == (0.029, 0.7, 1.0)
    assert R.preset("paper", 1) == (up,)
