"""Seeded plant / tip-load randomization and its feasibility share."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from ehagym.physics.coupled import ArmPlantParams
from ehagym.physics.params import ParameterError
from ehagym.scenario import randomization as R
from ehagym.scenario.feasibility import feasibility_margin

BASE = ArmPlantParams()


def _plain(obj: object) -> bool:
    if isinstance(obj, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in obj.items())
    if isinstance(obj, list):
        return all(_plain(v) for v in obj)
    return isinstance(obj, float | str | bool)


def test_same_seed_same_draws_and_different_seed_differs():
    a = R.draw_many(np.random.default_rng(7), 5, base=BASE)
    b = R.draw_many(np.random.default_rng(7), 5, base=BASE)
    c = R.draw_many(np.random.default_rng(8), 5, base=BASE)
    assert a == b
    assert a != c


def test_draw_is_plain_picklable_and_replays():
    rng = np.random.default_rng(11)
    for _ in range(10):
        d = R.draw(rng, base=BASE)
        assert _plain(d)
        assert pickle.loads(pickle.dumps(d)) == d
        assert json.loads(json.dumps(d)) == d
        # the dict alone rebuilds the plant, the load and the margin
        plant = R.plant_from_draw(d, BASE)
        m = feasibility_margin(plant, f_tip=lambda t, spec=d["load"]: R.tip_force(spec, t))
        assert m == pytest.approx(d["feasibility_margin"], rel=1e-12, abs=1e-6)
        assert d["feasible"] == (m > 0.0)


def test_draws_within_ranges():
    cfg = R.RandomizationConfig()
    rng = np.random.default_rng(3)
    for d in R.draw_many(rng, 50, cfg, BASE):
        for joint in ("upper", "fore"):
            for key, (lo, hi) in R.PAPER_THETA_BOUNDS.items():
                assert lo <= d[joint][key] <= hi
                assert getattr(cfg, key)[0] <= d[joint][key] <= getattr(cfg, key)[1]
        assert cfg.m_payload[0] <= d["m_payload"] <= cfg.m_payload[1]
        assert cfg.p_s[0] <= d["p_s"] <= cfg.p_s[1]
        plant = R.plant_from_draw(d, BASE)
        assert plant.upper.theta == pytest.approx(tuple(d["upper"][k] for k in R.PAPER_THETA_BOUNDS))
        assert plant.fore.p_s == d["p_s"] and plant.m_payload == d["m_payload"]


def test_nominal_draw_reproduces_the_nominal_plant():
    d = R.nominal_draw(BASE)
    plant = R.plant_from_draw(d, BASE)
    assert plant.upper.theta == pytest.approx(BASE.upper.theta, rel=1e-12)
    assert d["feasibility_margin"] == pytest.approx(feasibility_margin(BASE), rel=1e-9)
    assert d["feasible"]


def _v1_tip_force(spec: dict, t: np.ndarray) -> np.ndarray:
    """The tip force of a version-1 ``{"kind": ...}`` record, as that version computed it (the oracle)."""
    t = np.asarray(t, dtype=float)
    out = np.zeros(t.shape + (2,))
    kind = spec["kind"]
    if kind == "constant":
        out[...] = (spec["fx"], spec["fy"])
    elif kind == "step":
        out = np.where((t >= spec["t_step"])[..., None], np.array([spec["fx"], spec["fy"]]), 0.0)
    elif kind == "sinusoid":
        s = np.sin(2.0 * np.pi * spec["frequency"] * t + spec["phase"])[..., None]
        out = s * np.array([spec["fx"], spec["fy"]])
    elif kind == "smooth_random":
        for i, ax in enumerate(("x", "y")):
            a, f, ph = (np.asarray(spec[f"{k}_{ax}"], dtype=float) for k in ("amp", "freq", "phase"))
            out[..., i] = (a * np.sin(2.0 * np.pi * f * t[..., None] + ph)).sum(axis=-1)
    return out


V1_TIP_LOADS = [
    {"kind": "none"},
    {"kind": "constant", "fx": 1.0, "fy": -2.0},
    {"kind": "step", "fx": 3.0, "fy": -1.0, "t_step": 4.0},
    {"kind": "sinusoid", "fx": 2.0, "fy": -1.0, "frequency": 0.5, "phase": 0.3},
    {"kind": "smooth_random", "amp_x": [0.5, 0.2, 0.1, 0.7], "freq_x": [0.1, 0.4, 1.3, 1.9],
     "phase_x": [0.0, 1.0, 2.0, 3.0], "amp_y": [1.0, 0.0, 0.3, 0.2], "freq_y": [0.2, 0.3, 0.5, 1.1],
     "phase_y": [6.0, 0.5, 4.0, 1.5]},
]


@pytest.mark.parametrize("spec", V1_TIP_LOADS, ids=[s["kind"] for s in V1_TIP_LOADS])
def test_a_version_1_tip_load_is_read_as_the_same_force(spec):
    from ehagym.scenario.loads import tip_load_from_v1

    t = np.concatenate([np.linspace(0.0, 10.0, 1001), [4.0 - 1e-12, 4.0]])
    load = tip_load_from_v1(spec)
    assert load.dim == 2
    assert R.tip_force(load, t).tobytes() == _v1_tip_force(spec, t).tobytes()  # bit for bit
    assert R.tip_force(load.to_dict(), 0.3).shape == (2,)


def test_a_bad_version_1_tip_load_is_refused_naming_it():
    from ehagym.scenario.loads import tip_load_from_v1

    with pytest.raises(ValueError, match=r"'kind' one of \['none', 'constant'"):
        tip_load_from_v1({"kind": "gust"})
    with pytest.raises(ValueError, match=r"kind 'step' has the keys \['fx', 'fy', 't_step'\]"):
        tip_load_from_v1({"kind": "step", "fx": 1.0, "fy": 0.0})


def test_drawn_tip_loads_are_vector_loads_within_the_amplitude():
    from ehagym.scenario import loads

    t = np.linspace(0.0, 10.0, 1001)
    cfg = R.RandomizationConfig()
    rng = np.random.default_rng(5)
    kinds = set()
    for _ in range(60):
        load = R._draw_load(rng, cfg)
        assert isinstance(load, loads.VectorLoad) and loads.load_from_dict(load.to_dict()) == load
        kinds.add(tuple(type(c).__name__ for c in load.components))
        f = R.tip_force(load, t)
        assert np.all(np.abs(f) <= cfg.load_amplitude + 1e-12)
        if isinstance(load.components[0], loads.SineSumLoad):
            assert np.all(np.isfinite(f)) and np.ptp(f[:, 1]) > 0.0
    # every kind of LOAD_KINDS gets drawn: none and constant (both ConstantLoad), step, sine, sum of sines
    assert {k[0] for k in kinds} == {"ConstantLoad", "StepLoad", "SineLoad", "SineSumLoad"}


def test_default_distribution_keeps_95_percent_feasible():
    draws = R.draw_many(np.random.default_rng(2024), 400, base=BASE)
    share = np.mean([d["feasible"] for d in draws])
    assert share >= 0.95
    assert share < 1.0  # some draws (high b, heavy payload) are really out of reach


def test_paper_bounds_make_more_draws_infeasible():
    """With b up to the paper's 3000 N s/m the forearm's rod side binds more often."""
    rng = np.random.default_rng(9)
    draws = R.draw_many(rng, 150, R.RandomizationConfig.paper_bounds(), BASE)
    share = np.mean([d["feasible"] for d in draws])
    assert share < 0.9
    bad = [d for d in draws if not d["feasible"]]
    assert np.mean([d["fore"]["b"] for d in bad]) > 2500.0


def test_config_validation_and_loader(tmp_path):
    with pytest.raises(ValueError, match="paper's bounds"):
        R.RandomizationConfig(b=(1000.0, 2000.0))
    with pytest.raises(ValueError, match="low <= high"):
        R.RandomizationConfig(m_payload=(2.0, 1.0))
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text("randomization:\n  b: [1600, 2400]\n  p_s_bar: [39, 41]\n")
    cfg = R.load_randomization_config(cfg_file)
    assert cfg.b == (1600.0, 2400.0) and cfg.p_s == (39e5, 41e5)
    cfg_file.write_text("randomization:\n  bb: [1600, 2400]\n")
    with pytest.raises(ParameterError, match="unknown key"):
        R.load_randomization_config(cfg_file)
    assert R.load_randomization_config(tmp_path / "missing.yaml") == R.RandomizationConfig()


@pytest.mark.slow
def test_feasible_share_2000_draws():
    draws = R.draw_many(np.random.default_rng(0), 2000, base=BASE)
    assert np.mean([d["feasible"] for d in draws]) >= 0.95


def test_presets_by_name():
    assert R.PRESETS == ("default", "paper_bounds")
    assert R.preset("default") == R.RandomizationConfig()
    pb = R.preset("paper_bounds", horizon=3.0)
    assert pb == R.RandomizationConfig.paper_bounds(horizon=3.0)
    for key, rng in R.PAPER_THETA_BOUNDS.items():
        assert getattr(pb, key) == rng
    assert pb.b == (1500.0, 3000.0)
    # everything but theta as the default
    for key in ("m_payload", "p_s", "load_weights", "load_amplitude", "load_frequency"):
        assert getattr(pb, key) == getattr(R.RandomizationConfig(), key)
    with pytest.raises(ValueError, match=r"unknown randomization preset 'wide'; valid presets are"):
        R.preset("wide")
