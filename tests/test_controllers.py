"""Tests of the analytic controllers (agents/): blocks, laws, closed loop, configs, envs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference_laws.blocks import (
    DisturbanceObserver,
    DynamicSurface,
    ProjectedEstimator,
    StrictFeedback,
    project,
)

from agents.base import CONTROLLERS, Controller, build_controller
from ehagym.evaluation.cases import ARM_ENV_ID, EHA_ENV_ID, HOLD, constant_load, eha_case
from ehagym.evaluation.episode import EpisodeOutcome, run_controller
from ehagym.evaluation.metrics import saturation_fraction
from ehagym.physics.params import EHAParams, ParameterError

NOMINAL = EHAParams()
THETA_MIN = (1500.0, 2e8, 5e-3, 1e5)
THETA_MAX = (3000.0, 3e8, 6e-3, 2e5)
THETA0 = (2000.0, 2.3e8, 5.2e-3, 1.5e5)


def _eha(ctrl, T: float, transient: float = 0.5, **env) -> EpisodeOutcome:
    """``ctrl`` on the single-EHA study case (:func:`ehagym.evaluation.cases.eha_case`), one episode."""
    out = run_controller(EHA_ENV_ID, ctrl, env_kwargs=eha_case(T, **env), transient=transient)
    assert out.trace is not None and out.log is not None, out.result.reason
    return out


# ---- blocks -------------------------------------------------------------------------------------
def test_projection_stays_in_bounds_and_stops_at_a_bound():
    rng = np.random.default_rng(0)
    est = ProjectedEstimator(0.5, 0.0, 1.0, dt=0.1)
    for r in rng.normal(0.0, 5.0, 2000):
        th = est.update(float(r))
        assert 0.0 <= th <= 1.0
    # (16): at the upper bound an outward rate gives zero motion, an inward rate moves it
    assert project(1.0, 3.0, 0.0, 1.0) == 0.0
    assert project(0.0, -3.0, 0.0, 1.0) == 0.0
    assert project(1.0, -3.0, 0.0, 1.0) == -3.0
    assert project(0.5, 3.0, 0.0, 1.0) == 3.0
    est = ProjectedEstimator(0.9, 0.0, 1.0, dt=0.1)
    assert est.update(10.0) == 1.0  # a step across the bound stops on it
    assert est.update(10.0) == 1.0  # and stays there while the rate points outwards
    assert est.update(-1.0) == pytest.approx(0.9)  # an inward rate leaves the bound at once


@pytest.mark.parametrize("K_d", [50.0, 300.0, 1000.0])
def test_observer_error_decays_at_rate_Kd_on_constant_disturbance(K_d):
    dt, d = 1e-3, -85.0
    obs = DisturbanceObserver(K_d, dt)
    x2, errs = 0.0, []
    rng = np.random.default_rng(1)
    for _ in range(40):
        a = float(rng.normal(0.0, 50.0))  # known model acceleration, held over the period
        errs.append(d - obs.update(x2, a))
        x2 += dt * (a + d)  # exact for a held acceleration
    ratio = np.array(errs[2:12]) / np.array(errs[1:11])
    np.testing.assert_allclose(ratio, math.exp(-K_d * dt), rtol=1e-9)


def test_observer_in_closed_loop_converges_at_rate_Kd():
    """QLF-DOB (nominal theta) holding y = 0 against a constant 300 N load: |d - d_hat| ~ exp(-K_d t)."""
    K_d = 200.0
    slow = {"k1": 20.0, "k2": 50.0, "k3": 100.0, "k4": 100.0}  # a loop slow next to K_d
    ctrl = build_controller("qlf_dob", [NOMINAL], 1e-3, config={"K_d": K_d, "do_init": "zero", **slow})
    d_hat = _eha(ctrl, 0.05, 0.0, reference=HOLD, load=constant_load(300.0)).log["d_hat"][:, 0]
    err = np.abs(-300.0 / NOMINAL.m - d_hat)
    k = np.arange(2, 16)
    rate = -np.polyfit(k * 1e-3, np.log(err[k]), 1)[0]
    assert rate == pytest.approx(K_d, rel=0.15)
    assert err[40] < 0.05 * err[1]  # down to what the within-period variation of x3bar leaves


@pytest.mark.parametrize("mode", ["zoh", "foh"])
def test_dynamic_surface_matches_eq14_as_discretized(mode):
    """(14) solved exactly with beta held (zoh) or linear (foh) between samples."""
    tau, h = 2e-3, 1e-3
    f = DynamicSurface(tau, h, mode)
    rng = np.random.default_rng(2)
    betas = np.cumsum(rng.normal(0.0, 1.0, 60))
    a_exact = betas[0]
    for k, b in enumerate(betas):
        alpha, s, adot = f.update(float(b))
        if k > 0:
            b0, b1 = betas[k - 1], b
            e = math.exp(-h / tau)
            if mode == "zoh":  # tau a' + a = b0 on the whole period
                a_exact = b0 + (a_exact - b0) * e
            else:  # beta(t) = b0 + r t: a = beta - r tau + C exp(-t/tau)
                r = (b1 - b0) / h
                a_exact = b1 - r * tau + (a_exact - b0 + r * tau) * e
        assert alpha == pytest.approx(a_exact, rel=1e-12, abs=1e-12)
        assert s == pytest.approx(alpha - b) and adot == pytest.approx(-(alpha - b) / tau)
    # a ramp: foh returns its slope exactly, zoh overestimates it by h / (tau (1 - e))
    f = DynamicSurface(1e-3, 1e-3, mode)
    for k in range(50):
        _, _, adot = f.update(3.0 * k * 1e-3)
    gain = 1.0 if mode == "foh" else 1e-3 / (1e-3 * (1.0 - math.exp(-1.0)))
    assert adot == pytest.approx(3.0 * gain, rel=1e-6)


def test_strict_feedback_units_and_f32_form():
    sf = StrictFeedback(NOMINAL, "mm", "MPa", tanh_k=1e5)
    assert sf.g2 == pytest.approx(NOMINAL.A_a / NOMINAL.m * 1e9)
    th = NOMINAL.theta
    x = (1.0, 20.0, 2.5, 1.7, 0.05)  # mm, mm/s, MPa, MPa, mm
    x3d, x4d = sf.chamber_rates(*x, th)
    # theta2 f31 + theta3 f32 + theta4 g3 x5 is the x3bar rate of the model
    lhs = (th[1] * sf.f31(x[0], x[1]) + th[2] * sf.f32(x[0], x[2], x[3])
           + th[3] * sf.g3(x[0], x[2], x[3], x[4]) * x[4])
    assert lhs == pytest.approx(x3d - sf.v * x4d, rel=1e-6)
    printed = StrictFeedback(NOMINAL, "mm", "MPa", tanh_k=1e5, f32_printed=True)
    assert printed.f32(0.0, 2.5, 1.7) != pytest.approx(sf.f32(0.0, 2.5, 1.7))


def test_qlf_dob_virtual_control_derivatives_match_finite_differences():
    # on the reference law (tests/reference_laws), which the compiled kernel equals bit for bit
    from reference_laws.base import build_reference

    ctrl = build_reference("qlf_dob", [NOMINAL], 1e-3).actuators[0]
    sf, th = ctrl.sf, ctrl.theta
    x = np.array([3.0, 50.0, 2.6, 1.7, 0.05])
    ref = np.array([2.0, 60.0, -300.0, -2000.0, 1e4])
    d_hat, u_prev = -80e3, 0.8

    def xdot(x):
        a2 = sf.f21(x[0]) + th[0] * sf.f22(x[1]) + sf.g2 * (x[2] - sf.v * x[3]) + d_hat
        x3d, x4d = sf.chamber_rates(*x, th)
        return np.array([x[1], a2, x3d, x4d, (ctrl.Ksv * u_prev - x[4]) * sf.inv_Tsv])

    refd = np.array([ref[1], ref[2], ref[3], ref[4], 0.0])
    _, _, ald = ctrl.virtual_controls(tuple(x), tuple(ref), d_hat, u_prev)
    h = 1e-6
    _, ap, _ = ctrl.virtual_controls(tuple(x + h * xdot(x)), tuple(ref + h * refd), d_hat, u_prev)
    _, am, _ = ctrl.virtual_controls(tuple(x - h * xdot(x)), tuple(ref - h * refd), d_hat, u_prev)
    for i in range(3):
        assert ald[i] == pytest.approx((ap[i] - am[i]) / (2 * h), rel=1e-5)


# ---- configs and registry -------------------------------------------------------------------------
def test_registry_and_config_errors():
    with pytest.raises(ValueError, match="valid names are"):
        build_controller("lqr", [NOMINAL], 1e-3)
    with pytest.raises(ParameterError, match="unknown key.*k_5"):
        build_controller("blf_dsc", [NOMINAL], 1e-3, config={"k_5": 1.0})
    with pytest.raises(ParameterError, match="k1"):
        build_controller("qlf_dob", [NOMINAL], 1e-3, config={"k1": -3.0})
    with pytest.raises(ParameterError, match="K_d.*greater than or equal to 0"):
        build_controller("blf_dsc", [NOMINAL], 1e-3, config={"K_d": -1.0})
    with pytest.raises(ParameterError, match="dsc_discretization"):
        build_controller("blf_dsc", [NOMINAL], 1e-3, config={"dsc_discretization": "tustin"})
    with pytest.raises(ParameterError, match="theta0"):
        build_controller("blf_dsc", [NOMINAL], 1e-3, config={"theta0": [1.0, 2.3e8, 5.2e-3, 1.5e5]})
    with pytest.raises(ParameterError, match="k_p"):
        build_controller("pi", [NOMINAL], 1e-3, config={"k_p": "fast"})
    for name in CONTROLLERS:
        ctrl = build_controller(name, [NOMINAL, NOMINAL], 1e-3)
        assert isinstance(ctrl, Controller) and ctrl.n_actuators == 2


def test_per_actuator_overrides():
    ctrl = build_controller("pi", [NOMINAL, NOMINAL], 1e-3, config={"per_actuator": [{}, {"k_p": 7.0}]})
    assert ctrl.actuators[0].config.k_p == 100.0 and ctrl.actuators[1].config.k_p == 7.0


def test_predict_batch_and_episode_start():
    ctrl = build_controller("blf_dsc", [NOMINAL], 1e-3)
    obs = np.zeros((3, 12), dtype=np.float32)
    obs[:, 5] = [0.0, 0.05, -0.05]
    a, state = ctrl.predict(obs, episode_start=np.array([True, True, True]))
    assert a.shape == (3, 1) and a.dtype == np.float32 and state is None
    assert np.all(np.abs(a) <= 1.0)
    a1, _ = ctrl.predict(obs[0])
    assert a1.shape == (1,)


# ---- closed loop on the single EHA (the study case of ehagym.evaluation.cases) ---------------------
def test_pi_paper_gains_match_the_paper_range():
    m = _eha(build_controller("pi", [NOMINAL], 1e-3), 2.0).result.actuators[0]
    assert 1.5e-3 < m.e_max < 3.5e-3 and 0.5e-3 < m.sigma_e < 1.5e-3


def test_blf_dsc_keeps_both_barriers_on_the_nominal_eha():
    k_c1, bounds = 1e-3, (NOMINAL.x3bar_bounds[0] + 1e5, NOMINAL.x3bar_bounds[1] - 1e5)
    ctrl = build_controller("blf_dsc", [NOMINAL], 1e-3, k_c1=k_c1, x3bar_bounds=bounds)
    out = _eha(ctrl, 2.0)
    z1 = out.log["z1"][:, 0]
    assert np.max(np.abs(z1)) < k_c1  # from t = 0
    assert np.max(np.abs(out.trace.e)) < k_c1
    assert bounds[0] < out.trace.x3bar.min() and out.trace.x3bar.max() < bounds[1]


def test_printed_d_hat_sign_doubles_the_load():
    errs = {}
    for sign in ("corrected", "printed"):
        ctrl = build_controller("qlf_dob", [NOMINAL], 1e-3, config={"d_hat_sign": sign})
        out = _eha(ctrl, 0.3, reference=HOLD, load=constant_load(300.0))
        errs[sign] = np.abs(out.trace.e[-50:]).max()
    assert errs["corrected"] < 1e-5 < errs["printed"]


def test_signal_logging_does_not_change_the_law():
    """``log_signals=False`` records nothing and gives the same commands, bit for bit."""
    quiet = build_controller("blf_dsc", [NOMINAL], 1e-3, log_signals=False)
    logged = build_controller("blf_dsc", [NOMINAL], 1e-3)
    rng = np.random.default_rng(0)
    for _ in range(200):
        obs = rng.normal(0.0, 0.5, 12).astype(np.float32)
        obs[2], obs[3] = 1.2, 0.8
        a_q, _ = quiet.predict(obs)
        a_l, _ = logged.predict(obs)
        assert np.all(np.isfinite(a_q)) and a_q.tobytes() == a_l.tobytes()
    assert all(len(v) == 0 for v in quiet.log().values())
    assert all(len(v) == 200 for v in logged.log().values()) and logged.log()


# ---- adaptation -----------------------------------------------------------------------------------
# The four theta corners on which docs/controllers.md reports the criterion met; the other four
# corners of the study (benchmarks/controller_study.py adaptation) miss part of it, see the docs.
CORNERS = [THETA_MIN, (1500.0, 3e8, 6e-3, 1e5), (3000.0, 2e8, 5e-3, 2e5), (3000.0, 3e8, 5e-3, 1e5)]


def _ratio(th):
    """The combinations the paper's sine identifies: C_tl = theta3/theta2 and K_q = theta4/theta2."""
    return np.array([th[2] / th[1], th[3] / th[1]])


def _adaptation_run(theta_true, adapt, T=5.0):
    ctrl = build_controller("blf_dsc", [NOMINAL], 1e-3, config={"adapt": adapt, "theta_init": "config"})
    out = _eha(ctrl, T, params=NOMINAL.with_theta(theta_true))
    th = np.stack([out.log[f"theta_hat{i}"][:, 0] for i in range(1, 5)], axis=1)
    return out.result.actuators[0], th, out.trace


@pytest.mark.parametrize("theta_true", CORNERS)
def test_adaptation_identifies_the_excited_combinations(theta_true):
    """Theta corners, estimates from the paper's initial values (theta_init: config), observer on, 5 s."""
    cfg = build_controller("blf_dsc", [NOMINAL], 1e-3).actuators[0].config
    assert tuple(cfg.theta0) == THETA0 and cfg.K_d > 0.0
    m_on, th, out_on = _adaptation_run(theta_true, True)
    m_off, _, out_off = _adaptation_run(theta_true, False)
    err0 = np.abs(_ratio(THETA0) / _ratio(theta_true) - 1.0)
    err5 = np.abs(_ratio(th[-1]) / _ratio(theta_true) - 1.0)
    assert np.all(err5 <= 0.5 * err0)  # each identifiable combination halves its error within 5 s
    lo, hi = np.array(THETA_MIN), np.array(THETA_MAX)
    assert np.all((th >= lo) & (th <= hi))
    parked = np.all((th[-1000:] <= lo * (1 + 1e-9)) | (th[-1000:] >= hi * (1 - 1e-9)), axis=0)
    assert not np.any(parked[1:])  # theta_hat2..4 not parked on a projection bound for the last second
    upper = NOMINAL.x3bar_bounds[1]
    if theta_true[0] == THETA_MIN[0]:  # b = 1500: a plant that can follow the sine inside the bounds
        assert m_on.e_max <= m_off.e_max and m_on.sigma_e <= m_off.sigma_e
    else:  # b = 3000 needs more than the bounds allow at the sine's peaks: the bound is kept
        assert out_on.x3bar[500:].max() < upper


# ---- the envs -------------------------------------------------------------------------------------
@pytest.mark.parametrize("randomize", [False, True])
@pytest.mark.parametrize("env_id", ["ehagym/EHA-v0", "ehagym/HydraulicArm-v0"])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_runs_on_both_envs(env_id, name, randomize):
    import gymnasium as gym

    from agents.base import make_controller

    env = gym.make(env_id, episode_length=0.3, randomize=randomize)
    ctrl = make_controller(name, env)
    for seed in (0,) if randomize else (0, 1):
        obs, _ = env.reset(seed=seed)
        ctrl.reset()
        done = False
        while not done:
            a, _ = ctrl.predict(obs)
            assert a.shape == env.action_space.shape and np.all(np.isfinite(a))
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
        assert np.all(np.isfinite(info["true_state"]))
    lg = ctrl.log()
    assert all(v.shape[1] == env.unwrapped.n_actuators for v in lg.values())


def test_tuned_law_is_unit_invariant_once_weights_are_converted():
    """mm/MPa -> m/Pa: rates unchanged, W3 x a^2/p^2, k_theta x a^2 (docs/controllers.md)."""
    base = build_controller("blf_dsc", [NOMINAL], 1e-3).actuators[0].config
    a, p = 1e-3, 1e6
    conv = {"length_unit": "m", "pressure_unit": "Pa", "W3": base.W3 * a * a / (p * p),
            "k_theta": [k * a * a for k in base.k_theta],
            "sigma_eps": [base.sigma_eps[0] * a, base.sigma_eps[1] * a, base.sigma_eps[2] * p]}
    u_mm = _eha(build_controller("blf_dsc", [NOMINAL], 1e-3), 0.5, 0.0).trace.u
    u_si = _eha(build_controller("blf_dsc", [NOMINAL], 1e-3, config=conv), 0.5, 0.0).trace.u
    np.testing.assert_allclose(u_si, u_mm, atol=1e-6 * NOMINAL.u_max)


@pytest.mark.parametrize("name", ["blf_dsc_paper", "qlf_dob_paper"])
def test_printed_gains_saturate(name):
    """NOTES: with the printed gains the law is bang-bang at +-10 V."""
    out = _eha(build_controller(name, [NOMINAL], 1e-3), 1.0)
    assert saturation_fraction(out.trace, [NOMINAL.u_max])[0] > 0.9


#: chatter limit of the arm tests: TV(u) = sum |u_k - u_{k-1}| / T [V/s]; PI (paper gains) has 3-4 V/s,
#: the tunings of the arm tuning score 1-10 V/s, a chattering hand-picked tuning 1300-3900 V/s
ARM_TV_LIMIT = 40.0


def _arm_run(name: str) -> EpisodeOutcome:
    """``name`` on the nominal arm, 2.5 s, seed 0; metrics over the whole episode (transient 0)."""
    out = run_controller(ARM_ENV_ID, name, env_kwargs={"episode_length": 2.5}, transient=0.0)
    assert out.result.status == "ok", out.result.reason
    return out


@pytest.fixture(scope="module")
def arm_blf_run():
    return _arm_run("blf_dsc")


def test_blf_dsc_keeps_z1_inside_k_c1_on_the_nominal_arm(arm_blf_run):
    assert np.all(arm_blf_run.trace.z1 < 0.0)  # |e| < k_c1 from t = 0, both actuators


def _in_bounds(trace) -> bool:
    """``x3bar`` strictly inside the env's load-pressure bounds at every step, both actuators."""
    return bool(np.all(trace.x3bar_upper < 0.0) and np.all(trace.x3bar_lower < 0.0))


def test_blf_dsc_keeps_the_load_pressure_bounds_on_the_nominal_arm(arm_blf_run):
    assert _in_bounds(arm_blf_run.trace)


def _no_chatter(out: EpisodeOutcome) -> bool:
    """TV(u) below ARM_TV_LIMIT on both actuators and no step with the valve at +-10 V."""
    tv = [a.u_total_variation for a in out.result.actuators]
    return bool(np.all(np.array(tv) < ARM_TV_LIMIT) and np.all(np.abs(out.trace.u) < 0.999 * 10.0))


def test_blf_dsc_does_not_chatter_on_the_nominal_arm(arm_blf_run):
    """TV(u) below ARM_TV_LIMIT on both actuators and no saturation (a chattering tuning: 1300-3900 V/s)."""
    assert _no_chatter(arm_blf_run)


def test_qlf_dob_does_not_chatter_on_the_nominal_arm():
    out = _arm_run("qlf_dob")
    assert _no_chatter(out) and _in_bounds(out.trace)


def test_arm_model_mass_is_the_nominal_reflected_inertia():
    """The arm configs' m_model are M_ii / L_i'^2 of the nominal arm at mid-stroke (not the truth)."""
    import gymnasium as gym

    from agents.base import arm_reflected_masses, make_controller
    from agents.kernels import SF_INV_M
    from ehagym.physics.coupled import load_arm_plant_params

    expect = arm_reflected_masses(load_arm_plant_params())
    assert 100.0 < expect[0] < 1000.0 and 20.0 < expect[1] < 500.0  # hundreds of kg, not m_1f, m_2f
    env = gym.make("ehagym/HydraulicArm-v0")
    for name in ("qlf_dob", "qlf_dob_matched", "blf_dsc", "blf_dsc_bench"):
        acts = make_controller(name, env, log_signals=False).actuators
        for a, m in zip(acts, expect, strict=True):
            assert a.config.m_model == pytest.approx(m, rel=1e-4)
            assert a.constants()[SF_INV_M] == pytest.approx(1.0 / m, rel=1e-4)
    # the paper's reading stays available: m_model null is eq. (6) with m_1f / m_2f
    acts = make_controller("blf_dsc", env, config={"per_actuator": [{"m_model": None}] * 2}).actuators
    paper = [p.m for p in env.unwrapped.nominal_actuator_params]
    assert [1.0 / a.constants()[SF_INV_M] for a in acts] == pytest.approx(paper)
    assert acts[0].constants()[SF_INV_M] == pytest.approx(1.0 / 3.511)
    # single EHA: no override, the actuator's own mass
    single = build_controller("blf_dsc", [NOMINAL], 1e-3).actuators[0]
    assert single.constants()[SF_INV_M] == pytest.approx(1.0 / NOMINAL.m)
