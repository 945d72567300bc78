"""The one episode loop as the studies and tests call it (run_controller), its cases and metrics helpers."""

from __future__ import annotations

import numpy as np
import pytest

from agents.base import build_controller
from ehagym.evaluation import metrics as M
from ehagym.evaluation.cases import EHA_ENV_ID, HOLD, constant_load, eha_case, load_pulse
from ehagym.evaluation.episode import run_controller
from ehagym.evaluation.runner import evaluate
from ehagym.physics.params import EHAParams
from ehagym.scenario.loads import load_from_dict

NOMINAL = EHAParams()


def test_run_controller_is_the_episode_of_evaluate():
    """The same controller, env and seed: the result of evaluate, bit for bit (timings aside)."""
    kw = {"randomize": True, "episode_length": 1.0}
    res = evaluate(["pi"], EHA_ENV_ID, [3], env_kwargs=kw, workers=1)
    out = run_controller(EHA_ENV_ID, "pi", seed=3, env_kwargs=kw, record=False)
    assert out.result == res.episode("pi", 3) and out.trace is None and out.log is None
    assert out.result.actuators[0].e_max == res.episode("pi", 3).actuators[0].e_max


def test_a_controller_object_runs_on_a_copy_and_its_log_comes_back():
    ctrl = build_controller("blf_dsc", [NOMINAL], 1e-3)
    out = run_controller(EHA_ENV_ID, ctrl, env_kwargs=eha_case(0.2), transient=0.0)
    assert out.result.status == "ok" and out.result.n_steps == 200
    assert out.log["z1"].shape == (200, 1) and out.trace.e.shape == (200, 1)
    assert all(len(v) == 0 for v in ctrl.log().values())  # the object itself did not run
    with pytest.raises(ValueError, match="registry spec"):
        run_controller(EHA_ENV_ID, ctrl, config={"k1": 1.0})


def test_max_steps_ends_the_episode_early_with_metrics_of_what_ran():
    out = run_controller(EHA_ENV_ID, "pi", env_kwargs=eha_case(2.0), max_steps=700)
    assert out.result.status == "ok" and out.result.n_steps == 700 and not out.result.terminated
    assert out.trace.n_steps == 700 and out.result.actuators[0].e_max > 0.0


def test_eha_case_is_the_papers_scenario_at_rest():
    kw = eha_case(0.5, reference=HOLD, load=constant_load(300.0))
    out = run_controller(EHA_ENV_ID, "qlf_dob", env_kwargs=kw, transient=0.0)
    assert np.all(out.trace.y_d == 0.0)
    # started at rest on y_d(0) = 0 with the static pressures of the 300 N load: a small error only
    assert np.abs(out.trace.e).max() < 1e-4
    paper = run_controller(EHA_ENV_ID, "pi", env_kwargs=eha_case(0.5), transient=0.0).trace
    t = paper.t
    np.testing.assert_allclose(paper.y_d[:, 0], 0.029 * np.sin(1.4 * np.pi * t), atol=1e-12)
    pulse = load_from_dict(load_pulse(250.0, 1.2, 1.5))
    assert pulse.evaluate(np.array([1.1, 1.2, 1.49, 1.5]))[[0, 3]] == pytest.approx(
        300.0 + 100.0 * np.sin(2.0 * np.pi * np.array([1.1, 1.5])))
    assert pulse.evaluate(np.array([1.2]))[0] == pytest.approx(550.0 + 100.0 * np.sin(2.4 * np.pi))


def test_saturation_share_and_bound_excursion():
    dt = 0.1
    x3 = np.array([[0.0, 1e5], [3e6, 2e5], [-1e6, -3e6]])
    u = np.array([[10.0, 0], [9.995, -10.0], [-9.0, 0]])
    tr = M.EpisodeTrace(dt=dt, e=np.zeros((3, 2)), x3bar=x3, u=u, v=np.array([0.5, 0.5]),
                        x3bar_upper=x3 - 2.5e6, x3bar_lower=-2e6 - x3)
    np.testing.assert_allclose(M.saturation_fraction(tr, [10.0, 10.0]), [2 / 3, 1 / 3])
    np.testing.assert_allclose(M.bound_excursion(tr, (-2e6, 2.5e6)), [5e5, 1e6])
    np.testing.assert_allclose(M.bound_excursion(tr), M.bound_excursion(tr, (-2e6, 2.5e6)))
    bare = M.EpisodeTrace(dt=dt, e=np.zeros((3, 2)), x3bar=x3, u=tr.u, v=tr.v)
    with pytest.raises(ValueError, match="give the bounds"):
        M.bound_excursion(bare)
