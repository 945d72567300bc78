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
from ehagym.evaluation.episode import run_controller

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


#: blf_dsc with the spool virtual control's rate bound on (docs/controllers.md, "Randomized plants")
RATE_BOUND = {"beta3_bound": "rate_closed", "beta3_margin": 0.02}


def test_startup_keeps_the_load_pressure_inside_its_bounds():
    """No start-up excursion on 50 randomized plants with the rate bound; none without theta_init."""
    assert _startup_excursions("blf_dsc", RATE_BOUND) == []
    assert len(_startup_excursions("blf_dsc", {**RATE_BOUND, "theta_init": "config"})) >= 2


def test_startup_excursions_of_the_default_law_are_rare():
    """Default blf_dsc (no rate bound): at most a third of blf_dsc_plain's start-up excursions."""
    default = _startup_excursions("blf_dsc", None)
    plain = _startup_excursions("blf_dsc_plain", None)
    assert len(plain) >= 10
    assert 3 * len(default) <= len(plain)


class _Capped:
    """``inner``'s commands clipped to ``+-cap`` V while ``t_cap[0] <= t < t_cap[1]`` (a held-back valve)."""

    def __init__(self, inner, t_cap, cap: float, dt: float, u_max: float) -> None:
        self.inner, self.t_cap, self.lim, self.dt, self.k = inner, t_cap, cap / u_max, dt, 0

    def reset(self) -> None:
        self.inner.reset()
        self.k = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        action, _ = self.inner.predict(obs)
        if self.t_cap[0] <= self.k * self.dt < self.t_cap[1]:
            action = np.clip(action, -self.lim, self.lim)
        self.k += 1
        return action, None


def _windup_run(config: dict, t_cap=(0.5, 0.7), cap=0.1, T=1.2):
    """Nominal arm, valve capped at +-cap V over t_cap; (recovery time [s], in bounds after the cap)."""
    env = gym.make(ARM, episode_length=T)
    inner = make_controller("blf_dsc", env, config=config or None, log_signals=False)
    capped = _Capped(inner, t_cap, cap, 1e-3, env.unwrapped.nominal_actuator_params[0].u_max)
    out = run_controller(ARM, capped, env_kwargs={"episode_length": T}, transient=0.0)
    assert out.result.status == "ok", out.result.reason
    tr = out.trace
    e = np.abs(tr.e).max(axis=1)
    k1 = int(round(t_cap[1] / 1e-3))
    assert e[k1 - 50:k1].max() > 5e-3  # the cap does cost tracking
    late = np.nonzero(e[k1:] >= 1e-3)[0]
    recovery = (late[-1] + 1) * 1e-3 if len(late) else 0.0
    return recovery, bool(np.all(tr.x3bar_upper[k1:] < 0.0) and np.all(tr.x3bar_lower[k1:] < 0.0))


def test_anti_windup_recovers_and_keeps_the_pressure_bounds():
    """Default blf_dsc after 0.2 s of a +-0.1 V valve cap: |e| < 1 mm within 0.3 s and x3bar inside
    its bounds after the release; without anti-windup the bounds are broken."""
    t_on, ok_on = _windup_run({})
    _, ok_off = _windup_run({"anti_windup": False})
    assert t_on < 0.3
    assert ok_on
    assert not ok_off


def test_wider_anti_windup_trigger_recovers_sooner():
    """With the trigger widened to beta_2 clipped (valve_alpha2) the recovery is sooner than without
    anti-windup (0.203 against 0.214 s); the default trigger (input) is not (0.226 s)."""
    t_wide, ok_wide = _windup_run({"anti_windup_on": "valve_alpha2"})
    t_off, _ = _windup_run({"anti_windup": False})
    assert t_wide < t_off < 0.3
    assert ok_wide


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
