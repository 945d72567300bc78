"""Single-EHA plant, eq. (2)-(6): equations, balances, extensions outside the normal range."""

import dataclasses
import math

import numpy as np
import pytest

from ehagym.physics import eha
from ehagym.physics.linearize import hydraulic_natural_frequency, linearize_eha
from ehagym.physics.params import PAPER_CONFIG, EHAParams, ParameterError, load_eha_params, params_from_dict

P = EHAParams()


def eq6_literal(x, u, f_load, p):
    """Eq. (6) written out literally (with eq. (2)'s sign for the rod-side supply term)."""
    x1, x2, x3, x4, x5 = x
    h1 = p.beta_e / (p.V_0a + p.A_a * x1)
    h2 = p.beta_e / (p.V_0b - p.A_b * x1)
    s1 = (1 + np.sign(x5)) / 2
    s2 = (1 - np.sign(x5)) / 2
    kq = p.C_d * p.w * math.sqrt(2 / p.rho)
    return np.array([
        x2,
        (x3 * p.A_a - x4 * p.A_b - p.K * x1 - p.b * x2 - f_load) / p.m,
        h1 * (-p.A_a * x2 - p.C_tl * (x3 - x4))
        + h1 * kq * x5 * (s1 * math.sqrt(p.p_s - x3) + s2 * math.sqrt(x3 - p.p_r)),
        h2 * (p.A_b * x2 + p.C_tl * (x3 - x4))
        - h2 * kq * x5 * (s1 * math.sqrt(x4 - p.p_r) + s2 * math.sqrt(p.p_s - x4)),
        -x5 / p.T_sv + p.K_sv * u / p.T_sv,
    ])


def random_normal_states(rng, n):
    """States inside the normal range: pressures in [p_r, p_s], spool inside, away from stops."""
    return np.column_stack([
        rng.uniform(-0.029, 0.029, n), rng.uniform(-0.3, 0.3, n),
        rng.uniform(P.p_r + 1e5, P.p_s - 1e5, n), rng.uniform(P.p_r + 1e5, P.p_s - 1e5, n),
        rng.uniform(-0.9, 0.9, n) * P.x_vmax,
    ])


def test_derivative_equals_eq6_in_normal_range():
    rng = np.random.default_rng(0)
    x = random_normal_states(rng, 200)
    u = rng.uniform(-10, 10, 200)
    fl = rng.uniform(-800, 800, 200)
    p_sharp = dataclasses.replace(P, dp_cr=1e-2)  # regularization negligible: compare to 1e-9
    got = eha.derivative(x, u, fl, p_sharp)
    want = np.array([eq6_literal(x[i], u[i], fl[i], p_sharp) for i in range(200)])
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    # with the default transition pressure (0.1 bar) the flows differ by < 0.4 % at dp >= 1 bar
    got_default = eha.derivative(x, u, fl, P)
    np.testing.assert_allclose(got_default[:, :2], want[:, :2], rtol=1e-12)
    flow_a = P.K_q * np.abs(x[:, 4]) * np.sqrt(P.p_s - P.p_r)
    err = np.abs(got_default[:, 2] - want[:, 2]) * (P.V_0a + P.A_a * x[:, 0]) / P.beta_e
    assert np.all(err <= 4e-3 * flow_a + 1e-15)


def test_batch_equals_single_and_broadcasting():
    rng = np.random.default_rng(1)
    x = random_normal_states(rng, 12).reshape(3, 4, 5)
    u = rng.uniform(-10, 10, (3, 4))
    batch = eha.derivative(x, u, 250.0, P)
    assert batch.shape == (3, 4, 5)
    for i in range(3):
        for j in range(4):
            np.testing.assert_array_equal(batch[i, j], eha.derivative(x[i, j], u[i, j], 250.0, P))
    # u broadcasts from shape (4,), f_load scalar
    np.testing.assert_array_equal(eha.derivative(x, u[0], 0.0, P)[0], eha.derivative(x[0], u[0], 0.0, P))


def test_static_hold_needs_standing_valve_opening():
    x = eha.equilibrium_state(0.0, 300.0, P)  # K y + F_L = 300 N at mid-stroke
    u = x[4] / P.K_sv
    np.testing.assert_allclose(eha.derivative(x, u, 300.0, P), 0.0, atol=1e-6)
    assert 20e-6 < x[4] < 30e-6  # ~24 um of spool (NOTES: about 24 um, u ~ 0.03 V)
    assert 0.025 < u < 0.035
    # with the valve closed, leakage moves the piston
    assert abs(eha.derivative(np.r_[x[:4], 0.0], 0.0, 300.0, P)[2]) > 1e5


def test_volume_and_flow_balance():
    """Mass balance: p_dot V / beta = Q_a - A_a ydot - Q_leak (and the rod side) at any state."""
    rng = np.random.default_rng(2)
    x = random_normal_states(rng, 50)
    d = eha.derivative(x, 0.0, 0.0, P)
    q_a, q_b = eha.valve_flows(x[:, 4], x[:, 2], x[:, 3], P)
    v_a, v_b = eha.chamber_volumes(x[:, 0], P)
    leak = P.C_tl * (x[:, 2] - x[:, 3])
    np.testing.assert_allclose(d[:, 2] * v_a / P.beta_e, q_a - P.A_a * x[:, 1] - leak, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(d[:, 3] * v_b / P.beta_e, P.A_b * x[:, 1] + leak - q_b, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(v_a + v_b, P.V_t + (P.A_a - P.A_b) * x[:, 0], rtol=1e-12)
    # closed valve, no leakage: the volumes are compressed consistently with the piston motion
    q_a0, q_b0 = eha.valve_flows(0.0, 20e5, 20e5, P)
    assert q_a0 == 0.0 and q_b0 == 0.0


def test_valve_symmetry():
    """Opening +x_v against (p_a, p_b) mirrors opening -x_v with the chambers' roles exchanged."""
    for pa, pb in [(10e5, 30e5), (25e5, 5e5), (39e5, 3e5)]:
        qa_pos, qb_pos = eha.valve_flows(1e-3, pa, pb, P)
        # mirror: a chamber at p_s + p_r - p sees the same pressure drops
        qa_neg, qb_neg = eha.valve_flows(-1e-3, P.p_s + P.p_r - pa, P.p_s + P.p_r - pb, P)
        assert qa_pos == pytest.approx(-qa_neg, rel=1e-12)
        assert qb_pos == pytest.approx(-qb_neg, rel=1e-12)
    assert eha.regularized_sqrt(-4e5, P.dp_cr) == -eha.regularized_sqrt(4e5, P.dp_cr)


def test_flow_reverses_beyond_supply_and_return():
    qa, _ = eha.valve_flows(2e-3, P.p_s + 5e5, 20e5, P)  # chamber a above supply: flow back to supply
    assert qa < 0.0
    _, qb = eha.valve_flows(2e-3, 20e5, P.p_r - 1e5, P)  # chamber b below return, port open to tank
    assert qb < 0.0  # oil flows from tank into chamber b
    qa, _ = eha.valve_flows(-2e-3, P.p_r - 1e5, 20e5, P)  # a below return, open to tank: flows in
    assert qa > 0.0
    # the regularized flow is continuous and its slope is finite at zero pressure drop
    dp = np.linspace(-2 * P.dp_cr, 2 * P.dp_cr, 2001)
    q = eha.regularized_sqrt(dp, P.dp_cr)
    slope = np.diff(q) / np.diff(dp)
    assert slope.max() <= 1.0 / math.sqrt(P.dp_cr) * (1 + 1e-6)


def test_end_stops_push_back_only():
    half = P.stroke / 2
    assert eha.end_stop_force(half - 1e-4, 0.5, P) == 0.0
    assert eha.end_stop_force(half + 1e-4, 0.0, P) == pytest.approx(-P.k_stop * 1e-4)
    assert eha.end_stop_force(-half - 1e-4, 0.0, P) == pytest.approx(P.k_stop * 1e-4)
    # leaving the stop fast never pulls the piston back into it
    assert eha.end_stop_force(half + 1e-6, -1.0, P) == 0.0
    # a piston driven into the stop comes to rest within a fraction of a mm
    from ehagym.physics import eha_kernels, integrate
    from ehagym.physics.params import pack

    x = np.array([half - 1e-3, 0.3, 20e5, 20e5, 0.0])
    Pk = pack(dataclasses.replace(P, b=100.0))
    ymax = 0.0
    for _ in range(100):
        x = eha_kernels.eha_step(x, 0.0, 0.0, Pk, 1e-3, 10, integrate.DEFAULT_TOL)
        ymax = max(ymax, x[0])
    assert half < ymax < half + 5e-4


def test_cavitation_floor_holds():
    """Pulling a closed chamber apart cannot take its pressure far below p_vap."""
    from ehagym.physics import eha_kernels, integrate
    from ehagym.physics.params import pack

    x = np.array([0.0, 0.0, 5e5, 30e5, 0.0])
    pmin = np.inf
    for _ in range(50):  # a 1500 N pull, valve closed: chamber a expands
        x = eha_kernels.eha_step(x, 0.0, -1500.0, pack(P), 1e-3, 10, integrate.DEFAULT_TOL)
        pmin = min(pmin, x[2])
    assert P.p_vap - 0.2e5 < pmin < P.p_cav
    assert np.isfinite(x).all()
    assert eha.bulk_modulus(P.p_vap - 1e5, P) == pytest.approx(eha.BETA_FLOOR * P.beta_e)
    assert eha.bulk_modulus(P.p_r, P) == P.beta_e


def test_spool_saturation():
    assert eha.spool_rate(0.0, 50.0, P) == pytest.approx(P.K_sv * P.u_max / P.T_sv)
    assert eha.spool_rate(P.x_vmax, 10.0, P) == 0.0
    assert eha.spool_rate(-P.x_vmax, -10.0, P) == 0.0
    assert eha.spool_rate(P.x_vmax, -1.0, P) < 0.0


def test_derivative_is_deterministic_and_pure():
    rng = np.random.default_rng(3)
    x = random_normal_states(rng, 10)
    x_copy = x.copy()
    a = eha.derivative(x, 1.0, 100.0, P)
    b = eha.derivative(x, 1.0, 100.0, P)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(x, x_copy)


def test_linearization_modes():
    x0 = eha.equilibrium_state(0.0, 300.0, P)
    lin = linearize_eha(x0, x0[4] / P.K_sv, 300.0, P)
    assert np.all(lin.eigenvalues.real < 0)
    assert 2 * math.pi * 60 < hydraulic_natural_frequency(0.0, P) < 2 * math.pi * 80
    # the spool pole is -1/T_sv
    assert np.min(np.abs(lin.eigenvalues + 1 / P.T_sv)) < 1e-6 / P.T_sv
    # a lighter mass raises the hydraulic frequency as 1/sqrt(m)
    w_light = hydraulic_natural_frequency(0.0, P, mass=P.m / 4)
    assert w_light == pytest.approx(2 * hydraulic_natural_frequency(0.0, P))


def test_paper_config_is_table_one():
    p = load_eha_params(PAPER_CONFIG)
    assert p == EHAParams()
    assert p.m == 3.511 and p.K == 1000.0 and p.b == 2200.0
    assert p.theta == pytest.approx((2200.0, 2.2e8, 5.5e-3, 1.6368e5), rel=1e-4)
    lo, hi = p.x3bar_bounds
    assert lo / 1e5 == pytest.approx(-22.87, abs=0.01) and hi / 1e5 == pytest.approx(38.76, abs=0.01)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"mass": 1.0}, r"unknown key\(s\) \['mass'\].*valid keys"),
        ({"m": -1.0}, r"m: Input should be greater than 0.*allowed: gt 0"),
        ({"m": "heavy"}, r"m: Input should be a valid number"),
        ({"p_r": 50e5}, r"p_r must be < p_s"),
        ({"beta_e": 1e12}, r"beta_e: Input should be less than or equal to 3000000000"),
    ],
)
def test_config_errors_name_the_key_and_range(data, match):
    with pytest.raises(ParameterError, match=match):
        params_from_dict(EHAParams, data)


def test_params_are_frozen():
    with pytest.raises(Exception):  # noqa: B017 - pydantic raises its own frozen-instance error
        P.m = 2.0  # type: ignore[misc]
