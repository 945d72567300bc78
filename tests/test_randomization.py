"""Seeded plant / tip-load randomization and its feasibility share (issue 3, item 5)."""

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


def test_tip_force_kinds():
    t = np.linspace(0.0, 10.0, 1001)
    np.testing.assert_array_equal(R.tip_force({"kind": "none"}, t), 0.0)
    const = R.tip_force({"kind": "constant", "fx": 1.0, "fy": -2.0}, t)
    np.testing.assert_array_equal(const[-1], [1.0, -2.0])
    step = R.tip_force({"kind": "step", "fx": 3.0, "fy": -1.0, "t_step": 4.0}, t)
    np.testing.assert_array_equal(step[t < 4.0], 0.0)
    np.testing.assert_array_equal(step[t >= 4.0], np.broadcast_to([3.0, -1.0], step[t >= 4.0].shape))
    sine = R.tip_force({"kind": "sinusoid", "fx": 2.0, "fy": 1.0, "frequency": 0.5, "phase": 0.0}, t)
    np.testing.assert_allclose(sine[:, 0], 2.0 * np.sin(np.pi * t), atol=1e-12)
    assert R.tip_force({"kind": "constant", "fx": 1.0, "fy": 0.0}, 0.3).shape == (2,)
    with pytest.raises(ValueError, match="unknown tip-load kind"):
        R.tip_force({"kind": "gust"}, t)
    # drawn loads stay within the configured amplitude, and every kind gets drawn
    cfg = R.RandomizationConfig()
    rng = np.random.default_rng(5)
    kinds = set()
    for _ in range(60):
        spec = R._draw_load(rng, cfg)
        kinds.add(spec["kind"])
        f = R.tip_force(spec, t)
        assert np.all(np.abs(f) <= cfg.load_amplitude + 1e-12)
        if spec["kind"] == "smooth_random":
            assert np.all(np.isfinite(f)) and np.ptp(f[:, 1]) > 0.0
    assert kinds == set(R.LOAD_KINDS)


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
