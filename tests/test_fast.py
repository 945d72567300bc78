"""The compiled (numba) physics core agrees with the numpy reference path."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from ehagym.physics import eha, fast, integrate
from ehagym.physics.params import EHAParams

needs_numba = pytest.mark.skipif(
    not fast.AVAILABLE, reason=f"compiled path unavailable: {fast.UNAVAILABLE_REASON}"
)

DT = 1e-3


def _random_eha_params(rng: np.random.Generator, n: int) -> list[EHAParams]:
    """Plants with the paper's uncertain parameters drawn inside (and a little beyond) their bounds."""
    out = []
    for _ in range(n):
        beta = rng.uniform(2e8, 3e8)
        th = (rng.uniform(1500.0, 3000.0), beta, rng.uniform(5e-3, 6e-3), rng.uniform(1e5, 2e5))
        p = EHAParams(m=rng.uniform(0.1, 10.0), p_s=rng.uniform(30e5, 50e5), dp_cr=rng.uniform(1e3, 5e4))
        out.append(p.with_theta(th))
    return out


def _random_eha_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """States in the normal range and beyond it (past the stops, p < p_cav, p > p_s, |x_v| > x_vmax)."""
    return np.column_stack([
        rng.uniform(-0.045, 0.045, n),      # includes contact with both end stops (+-40 mm)
        rng.uniform(-0.6, 0.6, n),
        rng.uniform(-1.2e5, 55e5, n),       # below the cavitation floor up to above p_s
        rng.uniform(-1.2e5, 55e5, n),
        rng.uniform(-9e-3, 9e-3, n),        # beyond the spool limit
    ])


def test_module_imports_and_reports_without_numba() -> None:
    code = (
        "import ehagym, ehagym.physics.fast as f\n"
        "assert not f.AVAILABLE and f.UNAVAILABLE_REASON\n"
        "try:\n    f.require()\nexcept ImportError as e:\n    print('REASON', e)\n"
        "else:\n    raise SystemExit(1)\n"
    )
    env = dict(os.environ, EHAGYM_DISABLE_NUMBA="1")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "REASON" in res.stdout and "EHAGYM_DISABLE_NUMBA" in res.stdout


def test_pack_layout() -> None:
    p = EHAParams()
    v = fast.pack(p)
    assert v.shape == (fast.N_PARAMS,) and v.dtype == np.float64
    assert v[fast.I_KQ] == p.K_q and v[fast.I_V0A] == p.V_0a and v[fast.I_V0B] == p.V_0b
    assert v[fast.I_HALF] == 0.5 * p.stroke and v[fast.I_PS] == p.p_s
    assert fast.pack_batch(p, 3).shape == (3, fast.N_PARAMS)
    with pytest.raises(ValueError, match="parameter sets"):
        fast.pack_batch([p, p], 3)


@needs_numba
def test_eha_rhs_matches_numpy_at_random_states() -> None:
    rng = np.random.default_rng(1)
    n = 400
    plants = _random_eha_params(rng, 8)
    x = _random_eha_states(rng, n)
    u = rng.uniform(-12.0, 12.0, n)
    f = rng.uniform(-1500.0, 1500.0, n)
    which = rng.integers(0, len(plants), n)
    P = np.stack([fast.pack(plants[k]) for k in which])
    got = fast.eha_rhs(x, u, f, P)
    ref = np.stack([eha.derivative(x[i], u[i], f[i], plants[which[i]]) for i in range(n)])
    scale = np.abs(ref) + 1e-300
    assert np.all(np.abs(got - ref) <= 1e-9 * scale + 1e-300)
    # the random states do visit every branch of the extended model
    assert np.any(x[:, 0] > 0.04) and np.any(x[:, 0] < -0.04)
    assert np.any(x[:, 2] < 0.0) and np.any(x[:, 2] > 40e5) and np.any(np.abs(x[:, 4]) > 7.9e-3)


@needs_numba
def test_eha_step_single_and_batch_match_rk4_hold() -> None:
    rng = np.random.default_rng(2)
    n = 64
    plants = _random_eha_params(rng, n)
    x = _random_eha_states(rng, n)
    x[:, 0] *= 0.8
    u = rng.uniform(-10.0, 10.0, n)
    f = rng.uniform(-500.0, 500.0, n)
    P = fast.pack_batch(plants, n)
    batch = fast.eha_step_batch(x, u, f, P, DT, 7, parallel=True)
    np.testing.assert_array_equal(batch, fast.eha_step_batch(x, u, f, P, DT, 7, parallel=False))
    for i in range(0, n, 8):
        ref = integrate.rk4_hold(eha.derivative, x[i], DT, 7, u[i], f[i], plants[i])
        single = fast.eha_step(x[i], u[i], f[i], P[i], DT, 7)
        np.testing.assert_allclose(single, ref, rtol=1e-9, atol=0.0)
        np.testing.assert_allclose(batch[i], ref, rtol=1e-9, atol=0.0)


@needs_numba
def test_eha_trajectory_matches_numpy_over_5s() -> None:
    """Closed-loop PI on the paper's sine with a 300 + 100 sin(2 pi t) N load, 5 s, randomized plant.

    Four envs share one randomized plant (so that the numpy path runs batched) and differ in their
    PI gains and initial offsets; each path runs its own closed loop.
    """
    rng = np.random.default_rng(3)
    plant = _random_eha_params(rng, 1)[0]
    n, n_sub = 4, 2
    P = fast.pack_batch(plant, n)
    k_p = np.array([60.0, 100.0, 150.0, 250.0])
    x0 = np.tile(eha.equilibrium_state(0.0, 300.0, plant), (n, 1))
    x0[:, 0] += np.array([0.0, 1e-3, -2e-3, 3e-3])
    x_np, x_nb = x0.copy(), x0.copy()
    i_np = np.zeros(n)
    i_nb = np.zeros(n)
    err_y = err_p = y_peak = 0.0
    for k in range(5000):
        t = k * DT
        y_d = 0.029 * np.sin(1.4 * np.pi * t)
        f_l = np.full(n, 300.0 + 100.0 * np.sin(2.0 * np.pi * t))
        u_np = np.clip(k_p * (y_d - x_np[:, 0]) + 15.0 * i_np, -10.0, 10.0)
        u_nb = np.clip(k_p * (y_d - x_nb[:, 0]) + 15.0 * i_nb, -10.0, 10.0)
        i_np += (y_d - x_np[:, 0]) * DT
        i_nb += (y_d - x_nb[:, 0]) * DT
        x_np = integrate.rk4_hold(eha.derivative, x_np, DT, n_sub, u_np, f_l, plant)
        x_nb = fast.eha_step_batch(x_nb, u_nb, f_l, P, DT, n_sub)
        err_y = max(err_y, float(np.max(np.abs(x_np[:, 0] - x_nb[:, 0]))))
        err_p = max(err_p, float(np.max(np.abs(x_np[:, 2:4] - x_nb[:, 2:4]))))
        y_peak = max(y_peak, float(np.min(np.abs(x_nb[:, 0]))))
    assert np.all(np.isfinite(x_nb)) and y_peak > 0.02  # every env really tracked the sine
    assert err_y < 1e-6, err_y
    assert err_p < 0.1e5, err_p


# ---- error-controlled RODAS4 against Radau ------------------------------------------------------
def _radau_closed_loop(plant: EHAParams, x0: np.ndarray, control, load, n_steps: int):
    """Radau (rtol 1e-10) closed loop at 1 kHz with zero-order hold; returns states, inputs, loads."""
    from scipy.integrate import solve_ivp

    atol = np.array([1e-12, 1e-10, 1e-3, 1e-3, 1e-13])
    P = fast.pack(plant)
    P2 = P[None, :]
    x = x0.copy()
    xs, us, fs = [x], [], []
    state: dict = {}
    for k in range(n_steps):
        u = float(np.clip(control(k, x, state), -10.0, 10.0))
        f = float(load(k))
        ua, fa = np.array([u]), np.array([f])
        # the compiled right-hand side equals eha.derivative to rounding (tested above); it only
        # makes the reference affordable. Radau's accuracy is set by rtol/atol, not by the Jacobian.
        sol = solve_ivp(lambda _t, z, ua=ua, fa=fa: fast.eha_rhs(z[None, :], ua, fa, P2)[0], (0.0, DT), x,
                        method="Radau", rtol=1e-10, atol=atol,
                        jac=lambda _t, z, u=u: fast.eha_jac(z, u, 0.0, P))
        x = sol.y[:, -1]
        xs.append(x)
        us.append(u)
        fs.append(f)
    return np.array(xs), np.array(us), np.array(fs)


def _replay(x0: np.ndarray, us: np.ndarray, fs: np.ndarray, P: np.ndarray, **kw) -> np.ndarray:
    x = x0.copy()
    xs = [x]
    for u, f in zip(us, fs, strict=True):
        x = fast.eha_step(x, u, f, P, DT, kw.get("n_sub", 1), kw.get("tol", fast.DEFAULT_TOL))
        xs.append(x)
    return np.array(xs)


def _stress_case(p: EHAParams, k_p: float = 3000.0, n_steps: int = 500):
    """20 mm step out and back under a high-gain P controller (the valve saturates)."""
    def control(k: int, x: np.ndarray, _s: dict) -> float:
        return k_p * ((0.02 if k < n_steps // 2 else 0.0) - x[0])
    return _radau_closed_loop(p, eha.equilibrium_state(0.0, 0.0, p), control, lambda k: 0.0, n_steps)


def _sine_case(p: EHAParams, n_steps: int):
    """Paper's sine 29 sin(1.4 pi t) mm under PI (100, 15), load 300 + 100 sin(2 pi t) N."""
    def control(k: int, x: np.ndarray, s: dict) -> float:
        e = 0.029 * np.sin(1.4 * np.pi * k * DT) - x[0]
        s["i"] = s.get("i", 0.0) + e * DT
        return 100.0 * e + 15.0 * (s["i"] - e * DT)
    x0 = eha.equilibrium_state(0.0, 300.0, p)
    x0[1] = 0.029 * 1.4 * np.pi
    return _radau_closed_loop(p, x0, control, lambda k: 300.0 + 100.0 * np.sin(2.0 * np.pi * k * DT), n_steps)


@needs_numba
def test_eha_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(4)
    plants = _random_eha_params(rng, 4)
    x = _random_eha_states(rng, 200)
    for i in range(x.shape[0]):
        p = plants[i % 4]
        u = rng.uniform(-12.0, 12.0)
        jac = fast.eha_jac(x[i], u, 0.0, fast.pack(p))
        num = np.empty((5, 5))
        for j, d in enumerate((1e-6, 1e-4, 1.0, 1.0, 1e-9)):
            xp, xm = x[i].copy(), x[i].copy()
            xp[j] += d
            xm[j] -= d
            num[:, j] = (eha.derivative(xp, u, 0.0, p) - eha.derivative(xm, u, 0.0, p)) / (2.0 * d)
        row_scale = np.abs(num).max(axis=1, keepdims=True) + 1e-30
        assert np.all(np.abs(jac - num) <= 1e-5 * row_scale), (i, x[i], u)


@needs_numba
def test_rodas4_stress_case_within_bound_of_radau() -> None:
    p = EHAParams()
    xr, us, fs = _stress_case(p)
    # the case really drives both chambers to within 0.5 bar of p_s and of p_r
    assert p.p_s - xr[:, 2:4].max() < 0.5e5 and xr[:, 2:4].min() - p.p_r < 0.5e5
    assert abs(xr[249, 0] - 0.02) < 1e-3 and abs(xr[-1, 0]) < 2e-3
    got = _replay(xr[0], us, fs, fast.pack(p))
    assert np.abs(got[:, 0] - xr[:, 0]).max() < 1e-6
    assert np.abs(got[:, 2:4] - xr[:, 2:4]).max() < 0.1e5
    # ... which fixed-step RK4 at the old default sub-step (2e-5 s) does not meet
    rk4 = _replay(xr[0], us, fs, fast.pack(p), n_sub=50, tol=0.0)
    assert np.abs(rk4[:, 0] - xr[:, 0]).max() > 1e-6


def _check_sine(plants: tuple[EHAParams, ...], n_steps: int) -> None:
    for plant in plants:
        xr, us, fs = _sine_case(plant, n_steps)
        got = _replay(xr[0], us, fs, fast.pack(plant))
        assert np.abs(got[:, 0] - xr[:, 0]).max() < 1e-6
        assert np.abs(got[:, 2:4] - xr[:, 2:4]).max() < 0.1e5
        assert np.abs(xr[:, 0]).max() > 0.025


@needs_numba
def test_rodas4_paper_sine_within_bound_of_radau() -> None:
    _check_sine((EHAParams(),), 1500)


@needs_numba
@pytest.mark.slow
def test_rodas4_paper_sine_5s_two_plants() -> None:
    # nominal, and the stiffest corner of the paper's parameter bounds
    _check_sine((EHAParams(), EHAParams().with_theta((3000.0, 3e8, 6e-3, 2e5))), 5000)


@needs_numba
def test_rodas4_batch_equals_single() -> None:
    rng = np.random.default_rng(5)
    n = 32
    plants = _random_eha_params(rng, n)
    x = _random_eha_states(rng, n)
    x[:, 0] *= 0.8
    u = rng.uniform(-10.0, 10.0, n)
    f = rng.uniform(-500.0, 500.0, n)
    P = fast.pack_batch(plants, n)
    tol = fast.DEFAULT_TOL
    batch = fast.eha_step_batch(x, u, f, P, DT, 1, tol, parallel=True)
    np.testing.assert_array_equal(batch, fast.eha_step_batch(x, u, f, P, DT, 1, tol, parallel=False))
    for i in range(n):
        np.testing.assert_array_equal(batch[i], fast.eha_step(x[i], u[i], f[i], P[i], DT, 1, tol))
    assert np.all(np.isfinite(batch))
