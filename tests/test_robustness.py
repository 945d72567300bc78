"""Start-up and saturation behaviour of the model-based laws on the arm (docs/controllers.md,
"Randomized plants"). Seeds 30000-30049 and the nominal plant: disjoint from every evaluation,
judging and tuning seed.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ehagym  # noqa: F401  (registers the envs)
from agents.base import make_controller

DATA = Path(__file__).parent / "data" / "plain_laws_reference.json"
ARM = "ehagym/HydraulicArm-v0"


def _startup_excursions(name: str, config: dict | None, seeds=range(30000, 30050), steps=50) -> list[int]:
    """Seeds whose load pressure leaves ``x3bar_bounds`` within the first ``steps`` periods."""
    env = gym.make(ARM, randomize=True, episode_length=3.0)
    ctrl = make_controller(name, env, config=config, log_signals=False)
    bad = []
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        ctrl.reset()
        lo, hi = env.unwrapped.x3bar_bounds
        assert np.all((info["x3bar"] > lo) & (info["x3bar"] < hi))
        for _ in range(steps):
            action, _ = ctrl.predict(obs)
            obs, _, term, _, info = env.step(action)
            if term or not np.all((info["x3bar"] > lo) & (info["x3bar"] < hi)):
                bad.append(seed)
                break
    return bad


#: the start-up fixes of the default blf_dsc, each undone alone (docs/controllers.md)
NO_G3_FLOOR = {"sqrt_floor": 1e4}
NO_THETA_INIT = {"theta_init": "config"}


def test_startup_keeps_the_load_pressure_inside_its_bounds():
    """Default blf_dsc: no start-up excursion of x3bar on 50 randomized plants (first 50 ms)."""
    assert _startup_excursions("blf_dsc", None) == []


@pytest.mark.parametrize("undone", [NO_G3_FLOOR, NO_THETA_INIT], ids=["g3_floor", "theta_init"])
def test_startup_excursions_return_without_each_fix(undone):
    """Each start-up fix undone alone: x3bar leaves its bounds on at least two of the 50 plants."""
    assert len(_startup_excursions("blf_dsc", undone)) >= 2


def test_startup_excursions_of_the_plain_law():
    """blf_dsc_plain leaves the bounds on at least ten of the 50 plants."""
    assert len(_startup_excursions("blf_dsc_plain", None)) >= 10


def _windup_run(config: dict, t_cap=(0.5, 0.7), cap=0.1, T=1.2, name="blf_dsc"):
    """Nominal arm, valve capped at +-cap V over t_cap by a wrapper; (recovery time [s], in bounds)."""
    env = gym.make(ARM, episode_length=T)
    ctrl = make_controller(name, env, config=config or None, log_signals=False)
    obs, _ = env.reset(seed=0)
    lo, hi = env.unwrapped.x3bar_bounds
    u_max = env.unwrapped.nominal_actuator_params[0].u_max
    e, x3 = [], []
    for k in range(int(round(T / 1e-3))):
        action, _ = ctrl.predict(obs)
        if t_cap[0] <= k * 1e-3 < t_cap[1]:
            action = np.clip(action, -cap / u_max, cap / u_max)
        obs, _, term, _, info = env.step(action)
        assert not term
        e.append(np.abs(info["e"]).max())
        x3.append(info["x3bar"].copy())
    k1 = int(round(t_cap[1] / 1e-3))
    e_after, x3_after = np.array(e[k1:]), np.array(x3[k1:])
    assert np.array(e[k1 - 50:k1]).max() > 5e-3  # the cap does cost tracking
    late = np.nonzero(e_after >= 1e-3)[0]
    recovery = (late[-1] + 1) * 1e-3 if len(late) else 0.0
    return recovery, bool(np.all((x3_after > lo) & (x3_after < hi)))


def test_anti_windup_recovers_sooner_and_keeps_the_pressure_bounds():
    """Default blf_dsc after 0.2 s of a +-0.1 V valve cap: |e| < 1 mm within 0.3 s, sooner than
    without anti-windup, and x3bar inside its bounds after the release; without anti-windup the
    bounds are broken."""
    t_on, ok_on = _windup_run({})
    t_off, ok_off = _windup_run({"anti_windup": False})
    assert t_on < 0.3
    assert t_on < t_off
    assert ok_on
    assert not ok_off


@pytest.mark.parametrize("name", ["blf_dsc_plain", "qlf_dob_plain"])
def test_plain_laws_reproduce_the_previous_commands(name):
    """``*_plain`` gives the commands recorded from the laws with every start-up / saturation switch off."""
    ref = json.loads(DATA.read_text())[name]
    env = gym.make(ARM, randomize=True, episode_length=3.0)
    ctrl = make_controller(name, env, log_signals=False)
    for seed, r in ref.items():
        obs, info = env.reset(seed=int(seed))
        ctrl.reset()
        us = []
        for _ in range(300):
            action, _ = ctrl.predict(obs)
            us.append((action * 10.0).tolist())
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        np.testing.assert_array_equal(np.array(us[:60]), np.array(r["u"]))
        assert info["t"] == pytest.approx(r["t_end"]) and bool(term) == r["terminated"]
