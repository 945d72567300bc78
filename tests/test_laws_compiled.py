"""The compiled laws against their Python reference (tests/reference_laws) over whole randomized episodes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from reference_laws.base import make_reference

import ehagym  # noqa: F401
from agents.base import CONTROLLERS, make_controller

ARM = "ehagym/HydraulicArm-v0"
#: every registered controller (each one's law is compiled)
COMPILED = CONTROLLERS


def assert_close(a, b, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    if not np.array_equal(a, b, equal_nan=True):
        rel = np.abs(a - b) / np.maximum(np.abs(b), 1e-300)
        worst = float(np.nanmax(np.where(a == b, 0.0, rel)))
        assert worst <= 1e-12, f"{what}: largest relative difference {worst:.3g}"


def run_pair(name, env_kwargs, seed):
    env = gym.make(ARM, **env_kwargs)
    obs, _ = env.reset(seed=seed)
    fast = make_controller(name, env, log_signals=True)
    ref = make_reference(name, env, log_signals=True)
    n = 0
    done = False
    while not done:
        u, _ = fast.predict(obs)
        u_ref, _ = ref.predict(obs)
        assert u.dtype == u_ref.dtype == np.float32
        assert_close(u, u_ref, f"{name} seed {seed} step {n}: action")
        obs, _, term, trunc, _ = env.step(u_ref)
        done = term or trunc
        n += 1
    lf, lr = fast.log(), ref.log()
    assert set(lf) == set(lr)
    for k in lr:
        assert_close(lf[k], lr[k], f"{name} seed {seed}: logged {k}")
    return n


@pytest.mark.parametrize("name", COMPILED)
@pytest.mark.parametrize("randomize", [True, "paper_bounds"])
def test_compiled_law_equals_reference_over_episodes(name, randomize):
    steps = 0
    for seed in range(100_001, 100_011):  # whole episodes until 3 s of control are compared
        steps += run_pair(name, {"randomize": randomize, "episode_length": 1.5}, seed)
        if steps >= 3000:
            break
    assert steps >= 1500  # printed-gain configs lose some episodes early


#: config variants of the laws (every option that changes the arithmetic)
VARIANTS = {
    "blf_dsc": [
        {"beta3_bound": "bounds"}, {"beta3_bound": "closed"}, {"beta3_bound": "rate", "beta3_rate": 30.0},
        {"beta3_bound": "rate_closed", "beta3_margin": 0.05}, {"anti_windup": True, "anti_windup_on": "all"},
        {"anti_windup": True, "anti_windup_on": "adaptation"},
        {"anti_windup": True, "anti_windup_on": "valve_alpha2"},
        {"past_barrier": "floor"}, {"theta_init": "measured", "residual_tau": 0.02},
        {"theta_init": "measured", "theta_init_metric": "adaptation"}, {"dsc_discretization": "zoh"},
        {"s_sign_printed": True}, {"normalize_barriers": True},
        {"barrier_z3": "bounds", "alpha2_bound": "none"},
        {"barrier_z3": "bounds", "alpha2_bound": "bounds"}, {"do_init": "rest", "adapt": False},
        {"length_unit": "m", "pressure_unit": "Pa", "f32_printed": True, "sigma": [0.0, 0.0, 0.0, 0.0, 0.0]},
        {"past_barrier_z1": "feedback", "k_c1": 2e-4},
        {"past_barrier_z1": "feedback", "normalize_barriers": True},
        {"beta3_bound": "rate_closed", "beta3_transient": 0.05},
        {"beta3_bound": "bounds", "beta3_transient": 0.02, "beta3_transient_on": "start_saturation"},
    ],
    "qlf_dob": [
        {"theta_init": "config"}, {"d_hat_sign": "printed"}, {"do_init": "rest"}, {"anti_windup": False},
        {"anti_windup": True, "anti_windup_on": "all"}, {"anti_windup": False, "anti_windup_on": "input"},
        {"W1": 2.0, "W3": 0.5, "W4": 3.0}, {"K_d": 0.0}, {"theta": [2500.0, 2.5e8, 5.5e-3, 1.2e5]},
        {"length_unit": "m", "pressure_unit": "bar", "f32_printed": True, "sqrt_floor": 1e5},
    ],
}
CASES = [(name, i) for name, vs in VARIANTS.items() if name in COMPILED for i in range(len(vs))]


@pytest.mark.parametrize(("name", "i"), CASES)
def test_config_variants_equal_reference(name, i):
    cfg = VARIANTS[name][i]
    for seed in (100_005, 100_006):
        env = gym.make(ARM, randomize=True, episode_length=0.8)
        obs, _ = env.reset(seed=seed)
        fast = make_controller(name, env, config=cfg)
        ref = make_reference(name, env, config=cfg)
        done, t = False, 0
        while not done:
            u, _ = fast.predict(obs)
            u_ref, _ = ref.predict(obs)
            assert_close(u, u_ref, f"{name} {cfg} seed {seed} step {t}")
            obs, _, term, trunc, _ = env.step(u_ref)
            done, t = term or trunc, t + 1
        lf, lr = fast.log(), ref.log()
        for k in lr:
            assert_close(lf[k], lr[k], f"{name} {cfg} seed {seed}: logged {k}")


@pytest.mark.parametrize("name", COMPILED)
def test_compiled_law_equals_reference_with_bench_sensors(name):
    run_pair(name, {"randomize": True, "sensors": "bench", "episode_length": 1.0}, 100_004)


@pytest.mark.parametrize("name", COMPILED)
def test_batched_predict_equals_reference_per_env_across_resets(name):
    n = 5
    vec = gym.make_vec(ARM, num_envs=n, vectorization_mode="vector_entry_point", randomize=True,
                       episode_length=0.25)
    probe = gym.make(ARM, randomize=True)
    fast = make_controller(name, probe, log_signals=False)
    ref = make_reference(name, probe, log_signals=False)
    obs, _ = vec.reset(seed=200_000)
    start, ended = np.ones(n, bool), np.zeros(n, bool)
    resets = 0
    for t in range(600):
        u, _ = fast.predict(obs, episode_start=start)
        u_ref, _ = ref.predict(obs, episode_start=start)
        assert u.shape == (n, 2)
        assert_close(u, u_ref, f"{name} step {t}")
        # next-step autoreset: the observation after an ended one starts the new episode
        obs, _, term, trunc, _ = vec.step(u_ref)
        start, ended = ended, term | trunc
        resets += int(start.sum())
    assert resets >= 2 * n


def test_predict_rows_advances_only_the_given_envs():
    env = gym.make(ARM, randomize=True)
    obs, _ = env.reset(seed=3)
    a = make_controller("pi", env, log_signals=False)
    b = make_controller("pi", env, log_signals=False)
    rows = np.stack([obs, obs * np.float32(0.5), obs * np.float32(2.0)])
    full, _ = a.predict(rows)
    part = b.predict_rows(rows[[2, 0]], np.array([2, 0]))
    assert np.array_equal(part, full[[2, 0]])
    # env 1 of b has not moved: its next step equals a fresh controller's first
    c = make_controller("pi", env, log_signals=False)
    assert np.array_equal(b.predict_rows(rows[[1]], np.array([1])), c.predict(rows[1])[0][None])
