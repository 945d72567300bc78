"""The compiled integrators against a tight Radau reference (1 um in position, 0.1 bar in pressure)."""

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ehagym.physics import eha, eha_kernels, integrate
from ehagym.physics.integrate import DEFAULT_SUBSTEP, n_substeps
from ehagym.physics.params import EHAParams, pack, pack_batch

P = EHAParams()
DT = 1e-3
RADAU_ATOL = np.array([1e-10, 1e-8, 1e-2, 1e-2, 1e-11])


def closed_loop(stepper, controller, x0, load, n_steps):
    """Run a 1 kHz loop; the load is held over each control period like the input."""
    x, integ, xs, h = x0.copy(), 0.0, [x0.copy()], DT
    for k in range(n_steps):
        t = k * DT
        u = float(np.clip(controller(t, x, integ), -P.u_max, P.u_max))
        integ += controller.error(t, x) * DT
        x, h = stepper(x, u, load(t), h)
        xs.append(x)
    return np.array(xs)


def radau(x, u, fl, h):
    sol = solve_ivp(lambda t, z: eha.derivative(z, u, fl, P), (0.0, DT), x, method="Radau",
                    rtol=1e-9, atol=RADAU_ATOL)
    assert sol.success
    return sol.y[:, -1], h


def rodas(x, u, fl, h):
    return eha_kernels.eha_step(x, u, fl, pack(P), DT, n_substeps(DT), integrate.DEFAULT_TOL), h


def rk4(x, u, fl, h):
    return eha_kernels.eha_step(x, u, fl, pack(P), DT, n_substeps(DT), 0.0), h


class PI:
    """The paper's PI on the paper's sine (a plain test controller)."""

    def error(self, t, x):
        return 0.029 * np.sin(1.4 * np.pi * t) - x[0]

    def __call__(self, t, x, integ):
        return 100.0 * self.error(t, x) + 15.0 * integ


class HighGainP:
    """A 20 mm step under a P controller at 3000 V/m: saturates the valve, pins p_s and p_r."""

    def error(self, t, x):
        return 0.02 - x[0]

    def __call__(self, t, x, integ):
        return 3000.0 * self.error(t, x)


def sine_case():
    x0 = eha.equilibrium_state(0.0, 300.0, P)
    x0[1] = 0.029 * 1.4 * np.pi
    return PI(), x0, (lambda t: 300.0 + 100.0 * np.sin(2 * np.pi * t)), 1000


def stress_case():
    return HighGainP(), eha.equilibrium_state(0.0, 0.0, P), (lambda t: 0.0), 80


def errors(a, b):
    return np.abs(a[:, 0] - b[:, 0]).max(), np.abs(a[:, 2:4] - b[:, 2:4]).max()


@pytest.fixture(scope="module")
def references():
    cases = [("sine", sine_case), ("stress", stress_case)]
    return {name: closed_loop(radau, *case()) for name, case in cases}


def test_stress_case_reaches_supply_and_return(references):
    x = references["stress"]
    assert P.p_s - x[:, 2:4].max() < 0.5e5
    assert x[:, 2:4].min() - P.p_r < 0.5e5


@pytest.mark.parametrize("name", ["sine", "stress"])
def test_default_stepper_matches_radau(references, name):
    case = {"sine": sine_case, "stress": stress_case}[name]()
    ey, ep = errors(closed_loop(rodas, *case), references[name])
    assert ey < 1e-6, f"{name}: position error {ey * 1e6:.3f} um (tol={integrate.DEFAULT_TOL})"
    assert ep < 0.1e5, f"{name}: pressure error {ep / 1e5:.4f} bar"


def test_fixed_rk4_meets_bound_on_sine_only(references):
    ctrl, x0, load, _ = sine_case()
    ey, ep = errors(closed_loop(rk4, ctrl, x0, load, 400), references["sine"][:401])
    assert ey < 1e-6 and ep < 0.1e5
    # documented limitation: at DEFAULT_SUBSTEP the saturated step is far outside the bound
    ctrl, x0, load, _ = stress_case()
    ey, ep = errors(closed_loop(rk4, ctrl, x0, load, 40), references["stress"][:41])
    assert ey > 1e-6, "RK4 at the default sub-step unexpectedly meets the stress bound: update the docs"
    assert DEFAULT_SUBSTEP == 2e-5


@pytest.mark.parametrize("tol", [integrate.DEFAULT_TOL, 0.0])
def test_batched_step_equals_one_by_one(tol):
    rng = np.random.default_rng(0)
    x = np.stack([eha.equilibrium_state(y, 0.0, P) for y in rng.uniform(-0.02, 0.02, 4)])
    u = np.array([10.0, -10.0, 0.5, 0.0])
    fl = np.zeros(4)
    Pb = pack_batch(P, 4)
    for parallel in (False, True):
        xb = eha_kernels.eha_step_batch(x, u, fl, Pb, DT, 50, tol, parallel=parallel)
        for i in range(4):
            np.testing.assert_array_equal(xb[i], eha_kernels.eha_step(x[i], u[i], 0.0, Pb[i], DT, 50, tol))


def test_transition_pressure_is_negligible_for_tracking():
    """The laminar region (dp_cr = 0.1 bar) changes the paper's sine tracking by < 1 um (of 2.6 mm)."""
    global P
    ctrl, x0, load, n = sine_case()
    base = closed_loop(rodas, ctrl, x0, load, n)
    saved = P
    try:
        P = dataclasses.replace(saved, dp_cr=10.0)  # 1e3 times sharper
        sharp = closed_loop(rodas, ctrl, x0, load, n)
    finally:
        P = saved
    e_base = base[:, 0] - 0.029 * np.sin(1.4 * np.pi * DT * np.arange(n + 1))
    e_sharp = sharp[:, 0] - 0.029 * np.sin(1.4 * np.pi * DT * np.arange(n + 1))
    assert np.abs(e_base - e_sharp).max() < 1e-6
    assert abs(np.abs(e_base).max() - np.abs(e_sharp).max()) < 1e-6


def test_n_substeps():
    assert n_substeps(1e-3, 2e-5) == 50
    assert n_substeps(1e-3, 3e-4) == 4
    with pytest.raises(ValueError, match="dt and max_substep must be > 0"):
        n_substeps(0.0)
