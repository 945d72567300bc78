"""The compiled kernels (the package's one implementation of the physics) against the oracle.

``tests/oracle.py`` is the literal numpy transcription of the paper's equations; the kernels must
agree with it to 1e-9 relative, and run as Python (``NUMBA_DISABLE_JIT=1``) to the same
trajectories."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import oracle
import pytest

from ehagym.physics import arm_kernels, eha, eha_kernels, integrate, validation
from ehagym.physics.coupled import pack_arm, pack_arm_batch
from ehagym.physics.params import EHAParams, pack, pack_batch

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


def _trajectories(n_steps: int = 200) -> dict[str, list[list[float]]]:
    """True states and observations of both envs under seeded random actions (run in two processes)."""
    import gymnasium as gym

    import ehagym  # noqa: F401

    out: dict[str, list[list[float]]] = {}
    for env_id in ("ehagym/EHA-v0", "ehagym/HydraulicArm-v0"):
        env = gym.make(env_id, randomize=True)
        rng = np.random.default_rng(5)
        obs, info = env.reset(seed=21)
        rows = []
        for k in range(n_steps):
            scale = 1.5 if k % 40 < 30 else 0.3  # saturating most of the time, gentle in between
            a = (scale * rng.uniform(-1.0, 1.0, env.action_space.shape)).astype(np.float32)
            obs, _, term, trunc, info = env.step(a)
            rows.append([float(v) for v in info["true_state"]] + [float(v) for v in obs])
            if term or trunc:
                env.reset()
        out[env_id] = rows
    return out


def test_disable_jit_gives_the_same_trajectories() -> None:
    """``NUMBA_DISABLE_JIT=1`` runs the same kernels as Python: 200 steps agree to 1e-9 relative."""
    import json
    from pathlib import Path

    code = (
        "import json, sys; sys.path.insert(0, sys.argv[1]); import test_kernels\n"
        "print('TRAJ' + json.dumps(test_kernels._trajectories()))\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    res = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    py = json.loads(res.stdout.split("TRAJ", 1)[1])
    compiled = _trajectories()
    for env_id, rows in compiled.items():
        a = np.array(py[env_id])
        b = np.array(rows)
        assert a.shape == b.shape == (200, b.shape[1])
        scale = np.abs(b).max(axis=0)  # per component (a velocity crossing zero has no relative error)
        assert np.all(np.abs(a - b) <= 1e-9 * np.maximum(np.abs(b), 1e-3 * scale)), env_id
        assert np.ptp(b[:, 0]) > 0.0  # it moved


def test_compiled_path_is_the_only_one() -> None:
    import gymnasium as gym

    from ehagym.envs._stepper import Stepper

    env = gym.make("ehagym/EHA-v0")
    assert env.unwrapped.backend == "numba"
    with pytest.raises(ValueError, match="compiled kernels"):
        Stepper("eha", 1e-3, 50, backend="numpy")


def test_pack_layout() -> None:
    p = EHAParams()
    v = pack(p)
    assert v.shape == (eha_kernels.N_PARAMS,) and v.dtype == np.float64
    assert v[eha_kernels.I_KQ] == p.K_q and v[eha_kernels.I_V0A] == p.V_0a and v[eha_kernels.I_V0B] == p.V_0b
    assert v[eha_kernels.I_HALF] == 0.5 * p.stroke and v[eha_kernels.I_PS] == p.p_s
    assert pack_batch(p, 3).shape == (3, eha_kernels.N_PARAMS)
    with pytest.raises(ValueError, match="parameter sets"):
        pack_batch([p, p], 3)


def test_eha_rhs_matches_oracle_at_random_states() -> None:
    rng = np.random.default_rng(1)
    n = 400
    plants = _random_eha_params(rng, 8)
    x = _random_eha_states(rng, n)
    u = rng.uniform(-12.0, 12.0, n)
    f = rng.uniform(-1500.0, 1500.0, n)
    which = rng.integers(0, len(plants), n)
    P = np.stack([pack(plants[k]) for k in which])
    got = eha_kernels.eha_rhs(x, u, f, P)
    ref = np.stack([oracle.derivative(x[i], u[i], f[i], plants[which[i]]) for i in range(n)])
    scale = np.abs(ref) + 1e-300
    assert np.all(np.abs(got - ref) <= 1e-9 * scale + 1e-300)
    # the random states do visit every branch of the extended model
    assert np.any(x[:, 0] > 0.04) and np.any(x[:, 0] < -0.04)
    assert np.any(x[:, 2] < 0.0) and np.any(x[:, 2] > 40e5) and np.any(np.abs(x[:, 4]) > 7.9e-3)


def test_eha_step_single_and_batch_match_rk4_hold() -> None:
    rng = np.random.default_rng(2)
    n = 64
    plants = _random_eha_params(rng, n)
    x = _random_eha_states(rng, n)
    x[:, 0] *= 0.8
    u = rng.uniform(-10.0, 10.0, n)
    f = rng.uniform(-500.0, 500.0, n)
    P = pack_batch(plants, n)
    batch = eha_kernels.eha_step_batch(x, u, f, P, DT, 7, parallel=True)
    np.testing.assert_array_equal(batch, eha_kernels.eha_step_batch(x, u, f, P, DT, 7, parallel=False))
    for i in range(0, n, 8):
        ref = oracle.rk4_hold(oracle.derivative, x[i], DT, 7, u[i], f[i], plants[i])
        single = eha_kernels.eha_step(x[i], u[i], f[i], P[i], DT, 7)
        np.testing.assert_allclose(single, ref, rtol=1e-9, atol=0.0)
        np.testing.assert_allclose(batch[i], ref, rtol=1e-9, atol=0.0)


def test_eha_trajectory_matches_oracle_over_5s() -> None:
    """Closed-loop PI on the paper's sine with a 300 + 100 sin(2 pi t) N load, 5 s, randomized plant.

    Four envs share one randomized plant (so that the numpy path runs batched) and differ in their
    PI gains and initial offsets; each path runs its own closed loop.
    """
    rng = np.random.default_rng(3)
    plant = _random_eha_params(rng, 1)[0]
    n, n_sub = 4, 2
    P = pack_batch(plant, n)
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
        x_np = oracle.rk4_hold(oracle.derivative, x_np, DT, n_sub, u_np, f_l, plant)
        x_nb = eha_kernels.eha_step_batch(x_nb, u_nb, f_l, P, DT, n_sub)
        err_y = max(err_y, float(np.max(np.abs(x_np[:, 0] - x_nb[:, 0]))))
        err_p = max(err_p, float(np.max(np.abs(x_np[:, 2:4] - x_nb[:, 2:4]))))
        y_peak = max(y_peak, float(np.min(np.abs(x_nb[:, 0]))))
    assert np.all(np.isfinite(x_nb)) and y_peak > 0.02  # every env really tracked the sine
    assert err_y < 1e-6, err_y
    assert err_p < 0.1e5, err_p


# ---- error-controlled RODAS4 against Radau ------------------------------------------------------
# The reference cases of ehagym.physics.validation (one source for the tested and the reported numbers,
# benchmarks/accuracy.py): a Radau closed loop (rtol 1e-10) gives states and held inputs to replay.


def _check_within_bound(plant, ref, tol: float = integrate.DEFAULT_TOL) -> tuple[float, float]:
    R, U, F = ref
    X, _ = validation.replay(plant, R[0], U, F, 1, tol)
    ey, ep = validation.errors(plant, X, R)
    assert ey < 1e-6 and ep < 0.1e5, (ey, ep)
    return ey, ep


def test_eha_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(4)
    plants = _random_eha_params(rng, 4)
    x = _random_eha_states(rng, 200)
    for i in range(x.shape[0]):
        p = plants[i % 4]
        u = rng.uniform(-12.0, 12.0)
        jac = eha_kernels.eha_jac(x[i], u, 0.0, pack(p))
        num = np.empty((5, 5))
        for j, d in enumerate((1e-6, 1e-4, 1.0, 1.0, 1e-9)):
            xp, xm = x[i].copy(), x[i].copy()
            xp[j] += d
            xm[j] -= d
            num[:, j] = (oracle.derivative(xp, u, 0.0, p) - oracle.derivative(xm, u, 0.0, p)) / (2.0 * d)
        row_scale = np.abs(num).max(axis=1, keepdims=True) + 1e-30
        assert np.all(np.abs(jac - num) <= 1e-5 * row_scale), (i, x[i], u)


def test_rodas4_eha_stress_case_within_bound_of_radau() -> None:
    p = EHAParams()
    plant, (R, U, F) = validation.eha_stress(p)
    # the case really drives both chambers to within 0.5 bar of p_s and of p_r, and reaches its targets
    assert p.p_s - R[:, 2:4].max() < 0.5e5 and R[:, 2:4].min() - p.p_r < 0.5e5
    assert abs(R[249, 0] - 0.02) < 1e-3 and abs(R[-1, 0]) < 2e-3
    _check_within_bound(plant, (R, U, F))
    # ... where fixed-step RK4 at the old default sub-step (2e-5 s) is far outside the bound
    X, _ = validation.replay(plant, R[0], U, F, 50, 0.0)
    assert validation.errors(plant, X, R)[0] > 1e-5


def test_rodas4_eha_paper_sine_within_bound_of_radau() -> None:
    plant, ref = validation.eha_sine(EHAParams(), 1500)
    assert np.abs(ref[0][:, 0]).max() > 0.025
    _check_within_bound(plant, ref)


@pytest.mark.slow
def test_rodas4_eha_paper_sine_5s_two_plants() -> None:
    # nominal, and the stiffest corner of the paper's parameter bounds
    for p in (EHAParams(), EHAParams().with_theta((3000.0, 3e8, 6e-3, 2e5))):
        _check_within_bound(*validation.eha_sine(p, 5000))


def test_rodas4_batch_equals_single() -> None:
    rng = np.random.default_rng(5)
    n = 32
    plants = _random_eha_params(rng, n)
    x = _random_eha_states(rng, n)
    x[:, 0] *= 0.8
    u = rng.uniform(-10.0, 10.0, n)
    f = rng.uniform(-500.0, 500.0, n)
    P = pack_batch(plants, n)
    tol = integrate.DEFAULT_TOL
    batch = eha_kernels.eha_step_batch(x, u, f, P, DT, 1, tol, parallel=True)
    np.testing.assert_array_equal(batch, eha_kernels.eha_step_batch(x, u, f, P, DT, 1, tol, parallel=False))
    for i in range(n):
        np.testing.assert_array_equal(batch[i], eha_kernels.eha_step(x[i], u[i], f[i], P[i], DT, 1, tol))
    assert np.all(np.isfinite(batch))


def test_rodas4_solution_weights_are_the_last_stage_row() -> None:
    """The update ``y + sum_j m_j K_j`` is computed as ``Y_6 + K_6`` (``integrate._ros_accept``).

    That is the same sum in the same order only while ``m_j = a_6j`` (j < 6) and ``m_6 = 1``
    exactly (RODAS4 is stiffly accurate).
    """
    assert integrate._R_M.tolist()[:5] == integrate._R_A[integrate._R_STAGES - 1].tolist()
    assert integrate._R_M[integrate._R_STAGES - 1] == 1.0


# ---- coupled arm ----------------------------------------------------------------------------------
def _random_arm_params(rng: np.random.Generator, n: int):
    from ehagym.physics.coupled import ArmPlantParams

    out = []
    for _ in range(n):
        base = ArmPlantParams().with_payload(rng.uniform(0.0, 2.0))
        act = _random_eha_params(rng, 2)
        th = [a.theta for a in act]
        out.append(base.with_theta(th[0], th[1]).with_supply(rng.uniform(30e5, 50e5)))
    return out


def _random_arm_states(rng: np.random.Generator, n: int, p) -> np.ndarray:
    """Joint angles spanning both end stops of both cylinders, rates, pressures and spools beyond range."""
    from ehagym.physics import coupled

    # within each mount's reach: the forearm mount cannot extend past +39.9 mm, i.e. its upper stop
    y = np.column_stack([rng.uniform(-0.045, 0.0415, n), rng.uniform(-0.045, 0.0399, n)])
    x = coupled.state_from_cylinder(y, rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(-1.2e5, 55e5, (n, 2)),
                                    rng.uniform(-1.2e5, 55e5, (n, 2)), rng.uniform(-9e-3, 9e-3, (n, 2)), p)
    return x


def test_arm_rhs_matches_oracle_at_random_states() -> None:
    from ehagym.physics import coupled

    rng = np.random.default_rng(11)
    plants = _random_arm_params(rng, 4)
    for p in plants:
        n = 200
        x = _random_arm_states(rng, n, p)
        u = rng.uniform(-12.0, 12.0, (n, 2))
        f = rng.uniform(-100.0, 100.0, (n, 2))
        got = arm_kernels.arm_rhs(x, u, f, pack_arm_batch(p, n))
        ref = oracle.arm_plant_derivative(x, u, f, p)
        assert np.all(np.abs(got - ref) <= 1e-9 * np.abs(ref) + 1e-300)
        y = coupled.cylinder_kinematics(x, p)[0]
        assert np.any(y[:, 0] > 0.04) and np.any(y < -0.04)  # the end stops are exercised


def test_arm_jacobian_matches_finite_differences() -> None:

    rng = np.random.default_rng(12)
    p = _random_arm_params(rng, 1)[0]
    x = _random_arm_states(rng, 60, p)
    P = pack_arm(p)
    steps = (1e-7, 1e-7, 1e-5, 1e-5, 1.0, 1.0, 1e-9, 1.0, 1.0, 1e-9)
    for i in range(x.shape[0]):
        u = rng.uniform(-12.0, 12.0, 2)
        f = rng.uniform(-100.0, 100.0, 2)
        jac = arm_kernels.arm_jac(x[i], u, f, P)
        num = np.empty((10, 10))
        for j, d in enumerate(steps):
            xp, xm = x[i].copy(), x[i].copy()
            xp[j] += d
            xm[j] -= d
            num[:, j] = (oracle.arm_plant_derivative(xp, u, f, p)
                          - oracle.arm_plant_derivative(xm, u, f, p)) / (2.0 * d)
        row_scale = np.abs(num).max(axis=1, keepdims=True) + 1e-30
        assert np.all(np.abs(jac - num) <= 1e-5 * row_scale), i


def test_arm_step_single_and_batch_match_rk4_hold() -> None:

    rng = np.random.default_rng(13)
    p = _random_arm_params(rng, 1)[0]
    n = 16
    x = _random_arm_states(rng, n, p)
    u = rng.uniform(-10.0, 10.0, (n, 2))
    f = rng.uniform(-50.0, 50.0, (n, 2))
    P = pack_arm_batch(p, n)
    ref = oracle.rk4_hold(oracle.arm_plant_derivative, x, DT, 40, u, f, p)
    for par in (True, False):
        got = arm_kernels.arm_step_batch(x, u, f, P, DT, 40, parallel=par)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=0)
    single = arm_kernels.arm_step(x[3], u[3], f[3], P[3], DT, 40)
    np.testing.assert_allclose(single, ref[3], rtol=1e-9, atol=0)
    # RODAS4: batch (both dispatches) equals single
    tol = integrate.DEFAULT_TOL
    b = arm_kernels.arm_step_batch(x, u, f, P, DT, 1, tol, parallel=True)
    np.testing.assert_array_equal(b, arm_kernels.arm_step_batch(x, u, f, P, DT, 1, tol, parallel=False))
    np.testing.assert_array_equal(b[5], arm_kernels.arm_step(x[5], u[5], f[5], P[5], DT, 1, tol))


def _arm_trajectory(seconds: float) -> None:
    from ehagym.physics import coupled
    from ehagym.physics.coupled import ArmPlantParams

    p = ArmPlantParams()
    # P gains low enough that RK4 at 1e-4 s stays stable (where it is not, both paths amplify their
    # rounding differences alike and the comparison says nothing about the mirror)
    n, n_sub = 2, 10
    P = pack_arm_batch(p, n)
    w = np.array([1.4 * np.pi, 2.0 * np.pi])
    k_p = np.array([[50.0], [100.0]])
    x_np = np.repeat(coupled.equilibrium_state(np.zeros(2), p, yd=0.029 * w).reshape(1, -1), n, axis=0)
    x_nb = x_np.copy()
    err_y = err_p = 0.0
    zero = np.zeros((n, 2))
    for k in range(round(seconds / DT)):
        y_d = 0.029 * np.sin(w * k * DT)
        u_np = np.clip(k_p * (y_d - coupled.cylinder_kinematics(x_np, p)[0]), -10.0, 10.0)
        u_nb = np.clip(k_p * (y_d - coupled.cylinder_kinematics(x_nb, p)[0]), -10.0, 10.0)
        x_np = oracle.rk4_hold(oracle.arm_plant_derivative, x_np, DT, n_sub, u_np, zero, p)
        x_nb = arm_kernels.arm_step_batch(x_nb, u_nb, zero, P, DT, n_sub)
        y_np, y_nb = coupled.cylinder_kinematics(x_np, p)[0], coupled.cylinder_kinematics(x_nb, p)[0]
        err_y = max(err_y, float(np.max(np.abs(y_np - y_nb))))
        err_p = max(err_p, float(np.max(np.abs(x_np[:, [4, 5, 7, 8]] - x_nb[:, [4, 5, 7, 8]]))))
    assert np.all(np.isfinite(x_nb))
    assert err_y < 1e-6 and err_p < 0.1e5, (err_y, err_p)


def test_arm_trajectory_matches_oracle_half_second() -> None:
    _arm_trajectory(0.5)


@pytest.mark.slow
def test_arm_trajectory_matches_oracle_5s() -> None:
    _arm_trajectory(5.0)


def test_rodas4_arm_stress_case_within_bound_of_radau() -> None:
    from ehagym.physics.coupled import ArmPlantParams

    p = ArmPlantParams()
    plant, (R, U, F) = validation.arm_stress(p)
    pr = R[:, [4, 5, 7, 8]]
    assert p.upper.p_s - pr.max() < 0.5e5 and pr.min() - p.upper.p_r < 0.5e5
    _check_within_bound(plant, (R, U, F))


@pytest.mark.slow
def test_rodas4_arm_sine_5s_within_bound_of_radau() -> None:
    from ehagym.physics.coupled import ArmPlantParams

    _check_within_bound(*validation.arm_sine(ArmPlantParams(), 5000))


# ---- the array-level API is the kernels --------------------------------------------------------
def _close(got, ref, where: str) -> None:
    got, ref = np.asarray(got), np.asarray(ref)
    assert got.shape == ref.shape, (where, got.shape, ref.shape)
    assert np.all(np.abs(got - ref) <= 1e-9 * np.abs(ref) + 1e-300), where


def test_eha_array_functions_match_oracle() -> None:
    rng = np.random.default_rng(31)
    p = _random_eha_params(rng, 1)[0]
    x = _random_eha_states(rng, 300).reshape(3, 100, 5)  # leading batch axes broadcast
    u = rng.uniform(-12.0, 12.0, (3, 100))
    y, yd, pa, pb, xv = (x[..., i] for i in range(5))
    _close(eha.derivative(x, u, 250.0, p), oracle.derivative(x, u, 250.0, p), "derivative")
    flows = zip(eha.valve_flows(xv, pa, pb, p), oracle.valve_flows(xv, pa, pb, p), "ab", strict=True)
    for a, b, name in flows:
        _close(a, b, f"valve_flows {name}")
    for a, b in zip(eha.pressure_rates(y, yd, pa, pb, xv, p), oracle.pressure_rates(y, yd, pa, pb, xv, p),
                    strict=True):
        _close(a, b, "pressure_rates")
    _close(eha.bulk_modulus(pa, p), oracle.bulk_modulus(pa, p), "bulk_modulus")
    _close(eha.end_stop_force(y, yd, p), oracle.end_stop_force(y, yd, p), "end_stop_force")
    _close(eha.cylinder_force(pa, pb, yd, p), oracle.cylinder_force(pa, pb, yd, p), "cylinder_force")
    _close(eha.spool_rate(xv, u, p), oracle.spool_rate(xv, u, p), "spool_rate")
    _close(eha.regularized_sqrt(pa - pb, p.dp_cr), oracle.regularized_sqrt(pa - pb, p.dp_cr), "rsqrt")
    assert eha.regularized_sqrt(4.0, 0.0) == 2.0 and eha.regularized_sqrt(4.0, 0.0).shape == ()


def test_arm_array_functions_match_oracle() -> None:
    from ehagym.physics import arm, coupled

    rng = np.random.default_rng(32)
    p = _random_arm_params(rng, 1)[0]
    x = _random_arm_states(rng, 200, p)
    q, qd = x[:, 0:2], x[:, 2:4]
    tau = rng.uniform(-50.0, 50.0, (200, 2))
    f = rng.uniform(-100.0, 100.0, (200, 2))
    a, m_rod = p.arm, p.m_rod
    for mount, qi in ((a.shoulder, q[:, 0]), (a.elbow, q[:, 1])):
        for g, r in zip(arm.mount_terms(qi, mount), oracle.mount_terms(qi, mount), strict=True):
            _close(g, r, "mount_terms")
    _close(arm.mass_matrix(q, a, m_rod), oracle.mass_matrix(q, a, m_rod), "mass_matrix")
    _close(arm.gravity_torque(q, a), oracle.gravity_torque(q, a), "gravity_torque")
    _close(arm.bias_forces(q, qd, a, m_rod), oracle.bias_forces(q, qd, a, m_rod), "bias_forces")
    _close(arm.forward_dynamics(q, qd, tau, a, m_rod), oracle.forward_dynamics(q, qd, tau, a, m_rod), "fd")
    _close(arm.inverse_dynamics(q, qd, tau, a, m_rod), oracle.inverse_dynamics(q, qd, tau, a, m_rod), "id")
    _close(arm.tip_jacobian(q, a), oracle.tip_jacobian(q, a), "tip_jacobian")
    _close(arm.tip_torque(q, f, a), oracle.tip_torque(q, f, a), "tip_torque")
    _close(arm.tip_torque(q, (0.0, -9.81), a), oracle.tip_torque(q, (0.0, -9.81), a), "tip_torque bcast")
    u = rng.uniform(-12.0, 12.0, (200, 2))
    _close(coupled.derivative(x, u, f, p), oracle.arm_plant_derivative(x, u, f, p), "coupled.derivative")
    for g, r in zip(coupled.cylinder_kinematics(x, p), oracle.cylinder_kinematics(x, p), strict=True):
        _close(g, r, "cylinder_kinematics")


def test_flow_balance_matches_oracle() -> None:
    """The compiled steady state of a moving piston (initial states) equals the numpy bisection."""
    from ehagym.physics import coupled

    rng = np.random.default_rng(33)
    for p in _random_eha_params(rng, 4):
        force = rng.uniform(-3000.0, 3000.0, 200)
        yd = rng.uniform(-0.3, 0.3, 200)
        with np.errstate(all="ignore"):
            ref = oracle.flow_balanced_pressures(force, yd, p)
        got = coupled._flow_balanced_pressures(force, yd, p)
        for g, r in zip(got, ref, strict=True):
            np.testing.assert_array_equal(g, r)
        assert np.isfinite(got[0]).all()
