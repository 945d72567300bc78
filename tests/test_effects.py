"""The coupled arm's bench effects (seal friction, second-order spools, finite supply) against the oracle.

``tests/oracle.py`` transcribes each effect independently of the kernels; the kernels' right-hand
side must equal it to 1e-9 relative with each effect alone and all on, the analytic Jacobian must
equal a central difference of it, and the closed-loop stress case with the effects on must stay
within 1 um / 0.1 bar of Radau at the default stepping. A 1 % change of each effect's main
coefficient moves that trajectory by more than the bound, so those checks can fail.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import oracle
import pytest

from ehagym.physics import arm_fx_kernels, arm_kernels, coupled, effect_kernels, integrate, validation
from ehagym.physics.coupled import ArmPlantParams, pack_arm, pack_arm_batch
from ehagym.physics.effects import RANGES, PlantEffects, effect_error_scales, extend_state
from ehagym.physics.params import SpecError, params_from_dict

FRICTION = {"coulomb_force": 30.0, "static_force": 40.0, "stribeck_velocity": 5e-3}
SPOOL = {"spool_frequency": 2 * np.pi * 60.0, "spool_damping": 0.7}
SUPPLY = {"pump_flow": 3.75e-5, "supply_volume": 2e-4, "relief_gain": 1e-10}
CASES = {
    "friction": PlantEffects(**FRICTION),
    "spool": PlantEffects(**SPOOL),
    "supply": PlantEffects(**SUPPLY),
    "accumulator": PlantEffects(**SUPPLY, accumulator_volume=5e-5),
    "all": PlantEffects(**FRICTION, **SPOOL, **SUPPLY),
}
DT = 1e-3


def _plant(rng: np.random.Generator) -> ArmPlantParams:
    return ArmPlantParams().with_payload(rng.uniform(0.0, 2.0)).with_supply(rng.uniform(35e5, 45e5))


def _states(rng: np.random.Generator, n: int, p: ArmPlantParams, e: PlantEffects) -> np.ndarray:
    """States across both stops, slow and fast pistons, pressures beyond p_s and p_r, spools past travel."""
    y = np.column_stack([rng.uniform(-0.045, 0.0415, n), rng.uniform(-0.045, 0.0399, n)])
    yd = rng.uniform(-0.5, 0.5, (n, 2)) * rng.choice([1.0, 1e-2, 1e-3], (n, 2))  # through the Stribeck region
    pa, pb = rng.uniform(-1.2e5, 55e5, (n, 2)), rng.uniform(-1.2e5, 55e5, (n, 2))
    x = coupled.state_from_cylinder(y, yd, pa, pb, rng.uniform(-9e-3, 9e-3, (n, 2)), p)
    x = extend_state(x, e, p.upper.p_s)
    if e.second_order_spool:
        x[:, 10:12] = rng.uniform(-2.0, 2.0, (n, 2))
    if e.finite_supply:
        x[:, -1] = rng.uniform(10e5, 50e5, n)
    return x


# ---- configuration and packing ---------------------------------------------------------------
def test_effects_are_off_by_default_and_pack_to_zeros() -> None:
    p = ArmPlantParams()
    e = PlantEffects()
    assert not e.on and e.n_extra == 0
    np.testing.assert_array_equal(pack_arm(p, e), pack_arm(p))
    block = pack_arm(p)[effect_kernels.E0:]
    assert block.shape == (effect_kernels.N_EFFECTS,) and not np.any(block)
    assert pack_arm(p).shape == (arm_kernels.N_PARAMS_ARM,)
    x = coupled.equilibrium_state(np.zeros(2), p)
    np.testing.assert_array_equal(extend_state(x, e, p.upper.p_s), x)


def test_state_layout_and_error_scales() -> None:
    p = ArmPlantParams()
    x = coupled.equilibrium_state(np.zeros((3, 2)), p)
    assert [CASES[k].n_extra for k in ("friction", "spool", "supply", "all")] == [0, 2, 1, 3]
    xe = extend_state(x, CASES["all"], p.upper.p_s)
    assert xe.shape == (3, 13)
    np.testing.assert_array_equal(xe[:, :10], x)
    np.testing.assert_array_equal(xe[:, 10:12], 0.0)
    np.testing.assert_array_equal(xe[:, 12], p.upper.p_s)
    np.testing.assert_array_equal(effect_error_scales(CASES["all"]), [1e-3, 1e-3, 1e4])
    assert effect_kernels.state_size(pack_arm(p, CASES["all"])) == 13
    with pytest.raises(ValueError, match="entries"):
        arm_kernels.arm_rhs(x, np.zeros((3, 2)), np.zeros((3, 2)), pack_arm_batch(p, 3, CASES["spool"]))
    with pytest.raises(ValueError, match="10"):
        arm_kernels.arm_step_batch(xe, np.zeros((3, 2)), np.zeros((3, 2)), pack_arm_batch(p, 3), DT, 1, 0.1)


def test_effects_validate_their_fields() -> None:
    with pytest.raises(SpecError, match="static_force"):
        params_from_dict(PlantEffects, {"coulomb_force": 30.0, "static_force": 20.0})
    with pytest.raises(SpecError, match="supply_volume"):
        params_from_dict(PlantEffects, {"pump_flow": 1e-5, "supply_volume": 0.0})
    with pytest.raises(SpecError, match="unknown"):
        params_from_dict(PlantEffects, {"coulomb": 30.0})
    fields = [f.name for f in dataclasses.fields(PlantEffects)]
    assert sorted(RANGES) == sorted(fields)
    for name, (nominal, (lo, hi), source) in RANGES.items():
        assert lo <= nominal <= hi and source, name
    params_from_dict(PlantEffects, {k: v[0] for k, v in RANGES.items()})  # the nominal bench is valid


def test_effects_kernel_with_effects_off_gives_the_plain_kernel_bit_for_bit() -> None:
    rng = np.random.default_rng(40)
    p = _plant(rng)
    n = 16
    x = _states(rng, n, p, PlantEffects())
    u = rng.uniform(-10.0, 10.0, (n, 2))
    f = rng.uniform(-50.0, 50.0, (n, 2))
    P = pack_arm_batch(p, n)
    for tol, n_sub in ((integrate.DEFAULT_TOL, 1), (0.0, 20)):
        np.testing.assert_array_equal(arm_fx_kernels._arm_batch_serial_fx(x, u, f, P, DT, n_sub, tol),
                                      arm_kernels.arm_step_batch(x, u, f, P, DT, n_sub, tol))


def test_the_fixed_size_copy_agrees_with_the_dense_loop_of_the_size_read_from_the_plant() -> None:
    """The ``N_FULL`` copy (its stages split by the spools' pairs) against the dense loop of runtime size.

    RK4 has no solves: equal bytes. RODAS4 solves the same systems rounded differently: the same
    steps attempted and the periods' ends within 1e-9 relative plus 1e-6 of each state's error
    scale (the differences seen are about 1e-11 relative).
    """
    from ehagym.physics.arm_equations import J_ERR, _arm_period
    from ehagym.physics.jit import njit

    @njit()
    def runtime_size(x, u, f, P, dt, n_sub, tol, out, n):  # noqa: ANN001, ANN202 - a compiled kernel
        return _arm_period(x, u, f, P, dt, n_sub, tol, out, n, True, False)

    rng = np.random.default_rng(41)
    p = _plant(rng)
    e = CASES["all"]
    n = 8
    x = _states(rng, n, p, e)
    assert x.shape[1] == arm_fx_kernels.N_FULL
    P = pack_arm_batch(p, n, e)
    scale = np.concatenate([P[0, J_ERR:J_ERR + 4],
                            np.tile(arm_kernels.ARM_HYD_ERR_SCALE, 2), effect_error_scales(e)])
    differ = 0
    for tol, n_sub in ((integrate.DEFAULT_TOL, 1), (integrate.DEFAULT_TOL, 50), (0.0, 20)):
        for i in range(n):
            u = rng.uniform(-10.0, 10.0, 2)
            f = rng.uniform(-50.0, 50.0, 2)
            a, b = np.empty(x.shape[1]), np.empty(x.shape[1])
            tries = arm_fx_kernels._arm_one_fx(x[i], u, f, P[i], DT, n_sub, tol, a)
            assert runtime_size(x[i], u, f, P[i], DT, n_sub, tol, b, x.shape[1]) == tries
            if tol == 0.0:
                assert a.tobytes() == b.tobytes()
            else:
                gap = np.abs(a - b) / (1e-9 * np.abs(b) + 1e-6 * scale)
                assert np.all(gap <= 1.0), (tol, n_sub, i, gap.max())
                differ += int(a.tobytes() != b.tobytes())
    assert differ > 0  # the split solve is the one the copy runs


def test_the_spools_pairs_are_driven_by_the_command_alone() -> None:
    """The structure the split stages rely on: a spool pair's Jacobian rows are zero outside the pair.

    On states across stops and travel limits (spools past their travel, some moving on outward),
    with every effect on; the pairs and the coupled states together are the 13 states, once each.
    """
    pairs, coupled_idx = effect_kernels.SPOOL_PAIRS, effect_kernels.COUPLED_FULL
    assert sorted([*pairs.ravel(), *coupled_idx]) == list(range(arm_fx_kernels.N_FULL))
    rng = np.random.default_rng(43)
    p = _plant(rng)
    x = _states(rng, 60, p, CASES["all"])
    P = pack_arm(p, CASES["all"])
    stopped = 0
    for xi in x:
        J = arm_kernels.arm_jac(xi, rng.uniform(-12.0, 12.0, 2), rng.uniform(-50.0, 50.0, 2), P)
        for i, j in pairs:
            outside = np.ones(arm_fx_kernels.N_FULL, bool)
            outside[[i, j]] = False
            assert not np.any(J[[i, j]][:, outside]), (i, j)
            assert J[j, i] < 0.0 and J[j, j] < 0.0
            stopped += int(J[i, j] == 0.0)
    assert stopped > 0  # the stop's branch (x_v' = 0) was among them


def test_the_split_stage_solves_the_whole_system() -> None:
    """``_ros_start_split`` + ``_ros_stage_solve_split`` against the dense stages, on block-triangular J.

    The dense LU of the whole 13 x 13 ``G`` and the split solve agree to 1e-9 of the solution's
    largest entry (the worst of 300 systems is about 3e-11), over step sizes from 1e-9 to 1e-3 s
    and Jacobian entries spanning twelve decades.
    """
    from ehagym.physics.jit import njit

    pairs, coupled_idx = effect_kernels.SPOOL_PAIRS, effect_kernels.COUPLED_FULL

    @njit()
    def both(J, F, h):  # noqa: ANN001, ANN202 - a compiled kernel
        n = J.shape[0]
        fw, ch, piv = integrate._ros_work(n, integrate._u_pattern_size(n))
        K, G = fw[0:integrate._R_STAGES], fw[integrate._R_STAGES + n:integrate._R_STAGES + 2 * n]
        f0, fs = F[0].copy(), np.empty(n)
        integrate._ros_start(G, J, ch, piv, fs, f0, 0.0, h, 1.0, 0.0)
        dense = np.empty((integrate._R_STAGES, n))
        for s in range(integrate._R_STAGES):
            for i in range(n):
                fs[i] = F[s, i]
            integrate._ros_stage_solve(fs, K, s, ch, G, piv)
            dense[s] = K[s]
        integrate._ros_start_split(G, J, ch, piv, fs, f0, 0.0, h, 1.0, 0.0, pairs, coupled_idx)
        split = np.empty((integrate._R_STAGES, n))
        for s in range(integrate._R_STAGES):
            for i in range(n):
                fs[i] = F[s, i]
            integrate._ros_stage_solve_split(fs, K, s, ch, G, J, piv, pairs, coupled_idx, fw, fw.shape[0] - 1)
            split[s] = K[s]
        return dense, split

    rng = np.random.default_rng(44)
    n = arm_fx_kernels.N_FULL
    worst = 0.0
    for _ in range(300):
        J = rng.standard_normal((n, n)) * 10.0 ** rng.uniform(-3, 9, (n, n)) * (rng.random((n, n)) < 0.6)
        for i, j in pairs:
            keep = J[[i, j]][:, [i, j]].copy()
            J[[i, j], :] = 0.0
            J[np.ix_([i, j], [i, j])] = keep
        h = 10.0 ** rng.uniform(-9, -3)
        F = rng.standard_normal((integrate._R_STAGES, n)) * 10.0 ** rng.uniform(-3, 6, (1, n))
        dense, split = both(J, F, h)
        for s in range(integrate._R_STAGES):
            worst = max(worst, np.max(np.abs(split[s] - dense[s])) / np.max(np.abs(dense[s])))
    assert worst < 1e-9


def test_the_solve_over_the_upper_factors_pattern_gives_the_dense_solves_numbers() -> None:
    """``_lu_solve_u_pattern`` against ``_lu_solve``: equal bytes, on sparse factors and dense ones.

    Also the leading-block factorization: ``_lu(G, piv, m)`` of a larger ``G`` gives the bytes of
    ``_lu`` on the ``m x m`` block alone.
    """
    from ehagym.physics.jit import njit

    @njit()
    def both(A, B, extra):  # noqa: ANN001, ANN202 - a compiled kernel
        n = A.shape[0]
        G = A.copy()
        piv = np.empty(n + integrate._u_pattern_size(n), np.int64)
        integrate._lu(G, piv)
        integrate._u_pattern(G, piv, n)
        big = np.full((n + extra, n + extra), 7.0)
        big[:n, :n] = A
        piv_big = np.empty(n + extra, np.int64)
        integrate._lu(big, piv_big, n)
        dense, sparse = B.copy(), B.copy()
        for s in range(B.shape[0]):
            integrate._lu_solve(G, piv, dense, s)
            integrate._lu_solve_u_pattern(G, piv, sparse, s, n)
        return dense, sparse, piv, big[:n, :n].copy(), G, piv_big[:n].copy()

    rng = np.random.default_rng(5)
    swapped = 0
    for density in (0.25, 0.5, 1.0):
        for _ in range(200):
            n = int(rng.integers(2, 14))
            A = rng.standard_normal((n, n)) * (rng.random((n, n)) < density)
            A = np.where(A == 0.0, -0.0, A) + np.diag(rng.uniform(0.5, 2.0, n) * rng.choice([-1.0, 1.0], n))
            dense, sparse, piv, lead, G, piv_lead = both(
                A, rng.standard_normal((6, n)) * 10.0 ** rng.uniform(-6, 6, (6, 1)), int(rng.integers(1, 4)))
            assert dense.tobytes() == sparse.tobytes()
            assert lead.tobytes() == G.tobytes() and list(piv_lead) == list(piv[:n])
            swapped += int(np.any(piv[:n] != np.arange(n)))
            if density == 1.0:  # a dense factor: every entry right of the diagonal in the pattern
                assert list(piv[n:2 * n]) == list(range(n - 1, -1, -1))
    assert swapped > 100  # partial pivoting did swap rows in most of the cases


def test_friction_takes_its_fast_answer_only_where_the_divisions_would() -> None:
    """The test before the divisions answers as the divided speeds would, at and around both thresholds."""
    fc, f_s, vs, veps = 30.0, 40.0, 5e-3, 1e-3
    speeds = list(np.linspace(-0.1, 0.1, 2001))
    for edge in (6.0 * vs, 20.0 * veps, 6.0 * veps, 20.0 * vs):
        speeds += [edge * (1.0 + k * 2.0 ** -52) for k in range(-40, 41)]
        speeds += [edge * (1.0 + k * 2e-8) for k in range(-40, 41)]
    fast = slow = 0
    for v in speeds + [-v for v in speeds]:
        force, slope = effect_kernels._fric_s(v, fc, f_s, vs, veps)
        if abs(v / vs) > 6.0 and abs(v / veps) > 20.0:  # the formula's own test, on the quotients
            assert (force, slope) == ((fc if v > 0.0 else -fc), 0.0)
            fast += 1
        else:
            assert slope != 0.0 and abs(force) <= f_s  # the Stribeck and tanh terms evaluated
            slow += 1
    assert fast > 1000 and slow > 1000


# ---- the right-hand side and the Jacobian against the oracle -------------------------------------
@pytest.mark.parametrize("name", sorted(CASES))
def test_rhs_matches_oracle(name: str) -> None:
    e = CASES[name]
    rng = np.random.default_rng(41)
    for _ in range(2):
        p = _plant(rng)
        n = 300
        x = _states(rng, n, p, e)
        u = rng.uniform(-12.0, 12.0, (n, 2))
        f = rng.uniform(-100.0, 100.0, (n, 2))
        got = arm_kernels.arm_rhs(x, u, f, pack_arm_batch(p, n, e))
        ref = oracle.arm_plant_derivative_effects(x, u, f, p, e)
        assert np.all(np.abs(got - ref) <= 1e-9 * np.abs(ref) + 1e-300)
        # the effect changes the plant where it acts
        base = oracle.arm_plant_derivative(x[:, :10], u, f, p)
        assert np.any(np.abs(got[:, :10] - base) > 1e-6 * np.abs(base))


@pytest.mark.parametrize("name", sorted(CASES))
def test_jacobian_matches_central_differences_of_oracle(name: str) -> None:
    e = CASES[name]
    rng = np.random.default_rng(42)
    p = _plant(rng)
    x = _states(rng, 60, p, e)
    P = pack_arm(p, e)
    nx = x.shape[1]
    steps = [1e-7, 1e-7, 1e-5, 1e-5, 1.0, 1.0, 1e-9, 1.0, 1.0, 1e-9]
    steps += [1e-6, 1e-6] * e.second_order_spool + [1.0] * e.finite_supply
    for i in range(x.shape[0]):
        u = rng.uniform(-12.0, 12.0, 2)
        f = rng.uniform(-100.0, 100.0, 2)
        jac = arm_kernels.arm_jac(x[i], u, f, P)
        num = np.empty((nx, nx))
        for j, d in enumerate(steps):
            xp, xm = x[i].copy(), x[i].copy()
            xp[j] += d
            xm[j] -= d
            num[:, j] = (oracle.arm_plant_derivative_effects(xp, u, f, p, e)
                         - oracle.arm_plant_derivative_effects(xm, u, f, p, e)) / (2.0 * d)
        row_scale = np.abs(num).max(axis=1, keepdims=True) + 1e-30
        err = np.abs(jac - num) / row_scale
        assert np.all(err[:, 2:] <= 1e-5), (i, np.unravel_index(err[:, 2:].argmax(), err[:, 2:].shape))
        assert np.all(err[:, :2] <= 1e-4), i  # the joint-angle columns are forward differences


def test_step_single_and_batch_match_oracle_rk4() -> None:
    e = CASES["all"]
    rng = np.random.default_rng(43)
    p = _plant(rng)
    n = 8
    x = _states(rng, n, p, e)
    u = rng.uniform(-10.0, 10.0, (n, 2))
    f = rng.uniform(-50.0, 50.0, (n, 2))
    P = pack_arm_batch(p, n, e)
    ref = oracle.rk4_hold(oracle.arm_plant_derivative_effects, x, DT, 400, u, f, p, e)
    for par in (True, False):
        np.testing.assert_allclose(arm_kernels.arm_step_batch(x, u, f, P, DT, 400, parallel=par), ref,
                                   rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(arm_kernels.arm_step(x[2], u[2], f[2], P[2], DT, 400), ref[2],
                               rtol=1e-8, atol=1e-12)
    tol = integrate.DEFAULT_TOL
    b = arm_kernels.arm_step_batch(x, u, f, P, DT, 1, tol, parallel=True)
    np.testing.assert_array_equal(b, arm_kernels.arm_step_batch(x, u, f, P, DT, 1, tol, parallel=False))
    np.testing.assert_array_equal(b[5], arm_kernels.arm_step(x[5], u[5], f[5], P[5], DT, 1, tol))


# ---- closed loop against Radau ----------------------------------------------------------------
def _within_bound(plant, case) -> np.ndarray:
    R, U, F = case
    X, _ = validation.replay(plant, R[0], U, F, 1, integrate.DEFAULT_TOL)
    ey, ep = validation.errors(plant, X, R)
    assert ey < validation.BOUND_Y and ep < validation.BOUND_P, (ey, ep)
    return X


def test_stress_case_with_all_effects_within_bound_of_radau_and_sensitive() -> None:
    p = ArmPlantParams()
    e = CASES["all"]
    plant, case = validation.arm_stress(p, effects=e)
    R = case[0]
    assert R[:, 12].min() < 0.5 * p.upper.p_s  # the supply sags under the step: the pump is small
    assert np.ptp(R[:, 10:12]) > 0.1  # the spools move
    X = _within_bound(plant, case)
    # a 1 % change of each effect's main coefficient moves the trajectory by more than the bound
    for key in ("coulomb_force", "spool_frequency", "pump_flow"):
        other = validation.ArmPlant(p, dataclasses.replace(e, **{key: 1.01 * getattr(e, key)}))
        X2, _ = validation.replay(other, R[0], case[1], case[2], 1, integrate.DEFAULT_TOL)
        ey, ep = validation.errors(plant, X2, X)
        assert ey > validation.BOUND_Y or ep > validation.BOUND_P, (key, ey, ep)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["friction", "spool", "supply"])
def test_stress_case_with_each_effect_within_bound_of_radau(name: str) -> None:
    _within_bound(*validation.arm_stress(ArmPlantParams(), effects=CASES[name]))


@pytest.mark.slow
def test_sine_with_all_effects_within_bound_of_radau() -> None:
    _within_bound(*validation.arm_sine(ArmPlantParams(), 2000, effects=CASES["all"]))
